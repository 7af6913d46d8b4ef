"""Metric points: a run's series (loss, MSE, beacons, ...) as the worker's heartbeats send
them, inserted in one statement per heartbeat whatever its size, and read back thinned."""

from __future__ import annotations

import json

from sqlalchemy import Integer, delete, func, literal, select, text
from sqlalchemy.orm import Session

from service.models import MetricPoint


def finite(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if value == value and abs(value) != float("inf") else None


def add(session: Session, *, run_id: int, points: list[dict]) -> None:
    """Insert metric points in one statement whatever their number (PostgreSQL: three arrays
    through ``unnest``; SQLite: one JSON array through ``json_each``), leaving out points
    without a finite value; a point already stored (a retried heartbeat, a resumed run) is
    kept as it was."""
    # bound as floats: a history of whole numbers (a result keeps them as ints) beside fractions
    # is one double-precision array on PostgreSQL, which refuses a list of mixed types
    rows = [(p["name"], int(p["iteration"]), float(p["value"])) for p in points if finite(p["value"]) is not None]
    if not rows:
        return
    if session.get_bind().dialect.name == "postgresql":
        names, iterations, values = (list(column) for column in zip(*rows, strict=True))
        params = {"run_id": run_id, "names": names, "iterations": iterations, "values": values}
        session.execute(_INSERT_METRICS_PG, params)
    else:
        session.execute(_INSERT_METRICS_SQLITE, {"run_id": run_id, "rows": json.dumps(rows)})


_INSERT_METRICS_PG = text(
    "INSERT INTO metric_points (run_id, name, iteration, value) "
    "SELECT :run_id, t.n, t.i, t.v FROM unnest(CAST(:names AS text[]), CAST(:iterations AS bigint[]), "
    "CAST(:values AS double precision[])) AS t(n, i, v) "
    "ON CONFLICT (run_id, name, iteration) DO NOTHING")
_INSERT_METRICS_SQLITE = text(
    "INSERT INTO metric_points (run_id, name, iteration, value) "
    "SELECT :run_id, json_extract(j.value, '$[0]'), json_extract(j.value, '$[1]'), json_extract(j.value, '$[2]') "
    "FROM json_each(:rows) AS j WHERE true "  # "WHERE true": SQLite's upsert-after-SELECT rule
    "ON CONFLICT (run_id, name, iteration) DO NOTHING")


def clear(session: Session, *, run_id: int) -> None:
    session.execute(delete(MetricPoint).where(MetricPoint.run_id == run_id))


def history(session: Session, *, run_id: int, names: list[str] | None, max_points: int) -> dict:
    base = select(
        MetricPoint.name, MetricPoint.iteration, MetricPoint.value,
        func.row_number().over(partition_by=MetricPoint.name, order_by=MetricPoint.iteration).label("rn"),
        func.count().over(partition_by=MetricPoint.name).label("cnt"),
    ).where(MetricPoint.run_id == run_id)
    if names:
        base = base.where(MetricPoint.name.in_(names))
    sub = base.subquery()
    # "//": integer division on both databases ("/" is true division in SQLAlchemy 2, NUMERIC on
    # PostgreSQL, which then kept only the first and last points of a series)
    mp = literal(max_points, Integer)
    step = (sub.c.cnt + mp - 1) // mp
    query = select(sub.c.name, sub.c.iteration, sub.c.value).where(
        ((sub.c.rn - 1) % func.greatest(step, 1) == 0) | (sub.c.rn == sub.c.cnt)
        if session.get_bind().dialect.name == "postgresql"
        else ((sub.c.rn - 1) % func.max(step, 1) == 0) | (sub.c.rn == sub.c.cnt)
    ).order_by(sub.c.name, sub.c.iteration)
    out: dict[str, dict[str, list]] = {}
    for name, iteration, value in session.execute(query):
        series = out.setdefault(name, {"iteration": [], "value": []})
        series["iteration"].append(iteration)
        series["value"].append(value)
    return out


