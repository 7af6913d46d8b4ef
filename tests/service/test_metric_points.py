"""Metric points: a heartbeat's points go in with one INSERT whatever their number, the
non-finite ones left out and a point already stored kept as it was."""

from __future__ import annotations

from sqlalchemy import create_engine, event, select
from sqlalchemy.orm import Session

from service import metric_points
from service.models import MetricPoint
from tests.service.test_migrations import insert_experiment_and_run


def test_ten_thousand_points_are_one_statement(migrated_url):
    engine = create_engine(migrated_url)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
    statements = []
    event.listen(engine, "before_cursor_execute", lambda *args: statements.append(args[2]))
    points = [{"name": "mse", "iteration": i, "value": 1.0 / (i + 1)} for i in range(10_000)]
    points += [{"name": "mse", "iteration": 10_000, "value": float("nan")},
               {"name": "loss", "iteration": 0, "value": float("inf")}]
    with Session(engine) as session, session.begin():
        metric_points.add(session, run_id=1, points=points)
    inserts = [s for s in statements if s.lstrip().upper().startswith("INSERT")]
    assert len(inserts) == 1
    with Session(engine) as session, session.begin():
        metric_points.add(session, run_id=1, points=[{"name": "mse", "iteration": 5, "value": 99.0}])
    with Session(engine) as session:
        rows = session.execute(select(MetricPoint.name, MetricPoint.iteration, MetricPoint.value)
                               .order_by(MetricPoint.iteration)).all()
        assert len(rows) == 10_000 and {r.name for r in rows} == {"mse"}
        assert rows[5].value == 1.0 / 6  # the retried point kept as it was
        history = metric_points.history(session, run_id=1, names=["mse"], max_points=100)
        assert history["mse"]["iteration"][-1] == 9_999 and len(history["mse"]["iteration"]) <= 101
    engine.dispose()
