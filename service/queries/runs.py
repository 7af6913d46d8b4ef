"""Runs: the listing (filtered, sorted by a metric off its index), one run with its job and
map's name, its result stored, its deletion."""

from __future__ import annotations

from typing import Any

from sqlalchemy import delete as delete_rows
from sqlalchemy import func, select
from sqlalchemy.orm import Session, defer

from service import counters, metric_points
from service.errors import NotFound
from service.metric_points import finite
from service.models import Job, MapRecord, Run
from service.queries import maps

ORDERABLE = {"metrics.rmse": Run.rmse, "metrics.max_error": Run.max_error,
             "metrics.num_beacons": Run.num_beacons, "created_at": Run.created_at, "id": Run.id}


def page(session: Session, *, filters: dict[str, Any], order_by: str, limit: int, offset: int):
    # the map's name as a correlated subquery, evaluated for the page's rows only: a join
    # would let the planner loop over maps first and lose the metric index's order
    map_name = select(MapRecord.name).where(MapRecord.id == Run.map_id).scalar_subquery()
    query = select(Run, Job, map_name).join(Job, Job.run_id == Run.id)
    conditions = []
    if filters.get("experiment_id") is not None:
        conditions.append(Run.experiment_id == filters["experiment_id"])
    if filters.get("map"):
        record = maps.resolve(session, ref=filters["map"])
        conditions.append(Run.map_id == record.id)
    for key, column in (("kind", Run.kind), ("method", Run.method), ("state", Job.state),
                        ("channels", Run.channels), ("propagation", Run.propagation)):
        if filters.get(key) is not None:
            conditions.append(column == filters[key])
    query = query.where(*conditions)
    name = order_by.lstrip("-")
    descending = order_by.startswith("-")
    column = ORDERABLE[name]
    # ties go by id in the sort's direction, so an (x, id) index serves the whole order
    order = [column.desc(), Run.id.desc()] if descending else [column.asc(), Run.id.asc()]
    counted = select(func.count()).select_from(Run).join(Job, Job.run_id == Run.id)
    total = session.scalar(counted.where(*conditions))
    # a listing shows summaries: the JSON columns (spec, metrics, placement, error map) stay unread
    query = query.options(defer(Run.spec), defer(Run.metrics), defer(Run.placement), defer(Run.error_map))
    if not name.startswith("metrics."):
        return session.execute(query.order_by(*order).limit(limit).offset(offset)).all(), total
    # Runs without the metric come last on both databases. Two queries instead of one
    # "ORDER BY x IS NULL, x": that expression has no index, so every matching run would be
    # sorted for each page; this way the first page reads the index in order.
    measured = session.execute(query.where(column.is_not(None)).order_by(*order).limit(limit).offset(offset)).all()
    if len(measured) == limit:
        return measured, total
    if measured or offset == 0:
        skip = 0
    else:  # the page starts past the measured runs
        skip = offset - session.scalar(counted.where(*conditions, column.is_not(None)))
    unmeasured = session.execute(query.where(column.is_(None)).order_by(order[1])
                                 .limit(limit - len(measured)).offset(max(skip, 0))).all()
    return measured + unmeasured, total


def get(session: Session, *, run_id: int) -> tuple[Run, Job, str]:
    row = session.execute(
        select(Run, Job, MapRecord.name).join(Job, Job.run_id == Run.id)
        .join(MapRecord, MapRecord.id == Run.map_id).where(Run.id == run_id)
    ).first()
    return NotFound.unless(row, f"run {run_id}")


def record(session: Session, *, run_id: int) -> Run:
    """The run alone (its job and map unread)."""
    return NotFound.unless(session.get(Run, run_id), f"run {run_id}")


def finish_of(session: Session, *, run_id: int):
    """(map id, finished at) of a run, or None: what a picture of its result is keyed by."""
    return session.execute(select(Run.map_id, Job.finished_at).join(Job, Job.run_id == Run.id)
                           .where(Run.id == run_id)).first()


def store_result(session: Session, *, run: Run, result: dict) -> None:
    """Store a result document already validated against the result schema
    (``beaconlib.results.validate_result``): finite metrics, increasing iterations."""
    metrics = result.get("metrics") or {}
    run.metrics = metrics
    run.rmse = finite(metrics.get("rmse"))
    run.max_error = finite(metrics.get("max_error"))
    nb = metrics.get("num_beacons")
    run.num_beacons = nb if isinstance(nb, int) and not isinstance(nb, bool) else None
    run.placement = result.get("placement")
    run.error_map = result.get("error_map")
    # the stored history becomes the result's own: points an earlier lease (or this one's
    # heartbeats) sent are live progress, not the run's record
    metric_points.clear(session, run_id=run.id)
    history = result.get("history") or {}
    iterations = history.get("iteration")
    if iterations:
        points = [
            {"name": name, "iteration": it, "value": v}
            for name, values in history.items() if name != "iteration"
            for it, v in zip(iterations, values, strict=True)
        ]  # metric_points.add leaves out the nulls
        metric_points.add(session, run_id=run.id, points=points)


def delete(session: Session, *, run_id: int) -> Run:
    """Delete a run with its job, metric points and artifact rows (the database cascades;
    the files' bytes go with the next collection). A worker holding its job loses the lease
    (its next call is a 409). Its experiment stays, with the runs it has left."""
    run = record(session, run_id=run_id)
    session.execute(delete_rows(Run).where(Run.id == run_id))
    session.expunge(run)
    counters.bump(session)  # gone from every cached result at once
    return run
