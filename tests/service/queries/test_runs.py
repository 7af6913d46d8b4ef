"""Runs data access (service.queries.runs) on both databases: the listing sorted by a metric
(runs without it last in either direction, and pages that cross from the measured runs to
the unmeasured ones), one run, a result stored (only finite numbers in the metric columns,
its history as the run's metric points) and a run deleted (the results counter moves)."""

from __future__ import annotations

import pytest

from beaconlib import JobState
from service import counters, metric_points, queries, submission
from service.db import Database
from service.errors import NotFound
from service.models import Experiment, Job, MetricPoint, Run


def experiment(db: Database, seeds=(0,)) -> tuple[int, list[int]]:
    body = {"spec": {"preset": "smoke"}, "sweep": {"seed": list(seeds)}}
    with db.session() as session:
        made, _ = submission.submit_experiment(session, body=body, idempotency_key=None, max_attempts=3)
        return made.id, [run.id for run in made.runs]


def listed(db: Database, order_by: str, limit: int = 100, offset: int = 0, **filters) -> tuple[list[int], int]:
    with db.session() as session:
        rows, total = queries.runs.page(session, filters=filters, order_by=order_by, limit=limit, offset=offset)
        return [run.id for run, _job, _map in rows], total


@pytest.fixture
def measured(db):
    """Seven runs, four with an RMSE (two of them tied) and three without:
    (runs, {run id: rmse})."""
    _, runs = experiment(db, seeds=range(7))
    rmses = {runs[0]: 0.3, runs[2]: 0.1, runs[3]: 0.2, runs[5]: 0.1}
    with db.session() as session:
        for run_id, rmse in rmses.items():
            queries.runs.store_result(session, run=session.get(Run, run_id), result={"metrics": {"rmse": rmse}})
    return runs, rmses


def expected_order(runs, rmses, descending: bool) -> list[int]:
    """By RMSE (ties by id) in the sort's direction, then the runs without one by id in it."""
    sign = -1 if descending else 1
    with_metric = sorted(rmses, key=lambda r: (sign * rmses[r], sign * r))
    without = sorted((r for r in runs if r not in rmses), key=lambda r: sign * r)
    return with_metric + without


@pytest.mark.parametrize("descending", [False, True], ids=["ascending", "descending"])
def test_a_metric_order_puts_the_runs_without_it_last(db, measured, descending):
    runs, rmses = measured
    order_by = ("-" if descending else "") + "metrics.rmse"
    ids, total = listed(db, order_by)
    assert total == 7
    assert ids == expected_order(runs, rmses, descending)
    assert set(ids[4:]) == {runs[1], runs[4], runs[6]}  # the unmeasured ones, after every measured one


@pytest.mark.parametrize("descending", [False, True], ids=["ascending", "descending"])
def test_every_page_of_a_metric_order_is_its_slice_across_the_unmeasured_boundary(db, measured, descending):
    runs, rmses = measured
    order_by = ("-" if descending else "") + "metrics.rmse"
    whole = expected_order(runs, rmses, descending)
    for limit in (1, 2, 3, 5):
        # offsets before, at and past the 4 measured runs, and past the end
        for offset in range(0, 9):
            page = listed(db, order_by, limit=limit, offset=offset)
            assert page == (whole[offset:offset + limit], 7), (limit, offset)


def test_a_metric_order_with_a_filter_counts_and_pages_the_filtered_runs(db, measured):
    runs, rmses = measured
    _, others = experiment(db, seeds=(0, 1))  # two unmeasured runs of another experiment
    with db.session() as session:
        experiment_id = session.get(Run, runs[0]).experiment_id
        job = session.query(Job).filter_by(run_id=runs[4]).one()
        job.state, job.finished_at = JobState.CANCELLED, job.created_at
    whole = expected_order(runs, rmses, False)
    assert listed(db, "metrics.rmse", experiment_id=experiment_id) == (whole, 7)
    assert listed(db, "metrics.rmse", limit=2, offset=5, experiment_id=experiment_id) == (whole[5:7], 7)
    assert listed(db, "metrics.rmse", state="cancelled") == ([runs[4]], 1)
    queued = [r for r in whole if r != runs[4]] + others  # 4 measured, then 4 unmeasured by id
    assert listed(db, "metrics.rmse", state="queued") == (queued, 8)
    assert listed(db, "metrics.rmse", limit=3, offset=6, state="queued") == (others, 8)
    assert listed(db, "metrics.rmse", limit=3, offset=3, state="queued") == (queued[3:6], 8)


def test_a_column_order_ignores_the_metrics(db, measured):
    runs, _ = measured
    assert listed(db, "id") == (runs, 7)
    assert listed(db, "-id", limit=3, offset=1) == (runs[::-1][1:4], 7)


def test_get_a_run_with_its_job_and_maps_name_or_not_found(db):
    _, (run_id,) = experiment(db)
    with db.session() as session:
        run, job, map_name = queries.runs.get(session, run_id=run_id)
        assert (run.id, job.run_id, job.state, map_name) == (run_id, run_id, JobState.QUEUED, "map1")
        with pytest.raises(NotFound):
            queries.runs.get(session, run_id=run_id + 100)
        with pytest.raises(NotFound):
            queries.runs.record(session, run_id=run_id + 100)


def test_store_result_keeps_only_finite_numbers_in_the_metric_columns(db):
    _, (run_id,) = experiment(db)
    metrics = {"rmse": float("nan"), "max_error": float("inf"), "num_beacons": True}
    # a validated result never holds them (the JSON columns could not store them on
    # PostgreSQL): the columns are checked before anything is written
    with db.sessions() as session, session.no_autoflush:
        run = session.get(Run, run_id)
        queries.runs.store_result(session, run=run, result={"metrics": metrics})
        assert (run.rmse, run.max_error, run.num_beacons) == (None, None, None)
        assert run.metrics is metrics
        session.rollback()
    for bad in ("0.5", None, [0.5]):
        with db.sessions() as session, session.no_autoflush:
            run = session.get(Run, run_id)
            queries.runs.store_result(session, run=run, result={"metrics": {"rmse": bad, "max_error": -float("inf"),
                                                                            "num_beacons": 5.0}})
            assert (run.rmse, run.max_error, run.num_beacons) == (None, None, None), bad
            session.rollback()


def test_store_result_stores_the_metrics_placement_and_error_map(db):
    _, (run_id,) = experiment(db)
    result = {"metrics": {"rmse": 0.25, "max_error": 1, "num_beacons": 6, "p75_error": 0.3},
              "placement": {"beacons": [{"x": 0.1, "y": 0.2, "channel": 0}], "channels": 1},
              "error_map": {"xs": [0.0], "ys": [0.0], "errors": [[0.5]]}}
    with db.session() as session:
        queries.runs.store_result(session, run=session.get(Run, run_id), result=result)
    with db.session() as session:
        run = session.get(Run, run_id)
        assert (run.rmse, run.max_error, run.num_beacons) == (0.25, 1.0, 6)
        assert isinstance(run.num_beacons, int) and not isinstance(run.num_beacons, bool)
        assert run.metrics == result["metrics"]
        assert run.placement == result["placement"] and run.error_map == result["error_map"]
    with db.session() as session:  # a later result without them leaves none of the earlier one's
        queries.runs.store_result(session, run=session.get(Run, run_id), result={"metrics": {}})
    with db.session() as session:
        run = session.get(Run, run_id)
        assert (run.rmse, run.max_error, run.num_beacons, run.placement, run.error_map) == (None,) * 5


def test_store_result_makes_the_history_the_runs_metric_points(db):
    _, (run_id, other_id) = experiment(db, seeds=(0, 1))
    with db.session() as session:  # live progress from heartbeats, on this run and another
        metric_points.add(session, run_id=run_id, points=[{"name": "loss", "iteration": 99, "value": 9.0},
                                                          {"name": "stale", "iteration": 1, "value": 1.0}])
        metric_points.add(session, run_id=other_id, points=[{"name": "loss", "iteration": 1, "value": 7.0}])
    history = {"iteration": [1, 2, 3], "loss": [0.5, None, 0.25], "beacons": [4.0, 5.0, 6.0]}
    with db.session() as session:
        queries.runs.store_result(session, run=session.get(Run, run_id), result={"metrics": {}, "history": history})
    with db.session() as session:
        points = {(p.name, p.iteration, p.value) for p in session.query(MetricPoint).filter_by(run_id=run_id)}
        assert points == {("loss", 1, 0.5), ("loss", 3, 0.25), ("beacons", 1, 4.0), ("beacons", 2, 5.0),
                          ("beacons", 3, 6.0)}  # the null left out, the heartbeats' points gone
        assert [(p.name, p.value) for p in session.query(MetricPoint).filter_by(run_id=other_id)] == [("loss", 7.0)]
    with db.session() as session:  # a result without a history leaves the run none
        queries.runs.store_result(session, run=session.get(Run, run_id), result={"metrics": {}, "history": {}})
    with db.session() as session:
        assert session.query(MetricPoint).filter_by(run_id=run_id).count() == 0


def test_store_result_takes_a_history_with_whole_numbers_as_a_validated_result_keeps_them(db):
    _, (run_id,) = experiment(db)
    history = {"iteration": [1, 2], "loss": [0.5, 1], "beacons": [4, 5]}  # validate_result keeps ints as ints
    with db.session() as session:
        queries.runs.store_result(session, run=session.get(Run, run_id), result={"metrics": {}, "history": history})
    with db.session() as session:
        points = {(p.name, p.iteration, p.value) for p in session.query(MetricPoint).filter_by(run_id=run_id)}
        assert points == {("loss", 1, 0.5), ("loss", 2, 1.0), ("beacons", 1, 4.0), ("beacons", 2, 5.0)}


def test_delete_removes_the_run_with_its_job_and_moves_the_results_counter(db):
    experiment_id, (gone, kept) = experiment(db, seeds=(0, 1))
    with db.session() as session:
        metric_points.add(session, run_id=gone, points=[{"name": "loss", "iteration": 1, "value": 1.0}])
        before = counters.value(session)
    with db.session() as session:
        deleted = queries.runs.delete(session, run_id=gone)
        assert deleted.id == gone
    with db.session() as session:
        assert counters.value(session) == before + 1
        assert session.get(Run, gone) is None and session.query(Job).filter_by(run_id=gone).count() == 0
        assert session.query(MetricPoint).filter_by(run_id=gone).count() == 0
        assert [run.id for run in session.get(Experiment, experiment_id).runs] == [kept]
    with db.session() as session, pytest.raises(NotFound):
        queries.runs.delete(session, run_id=gone)
    with db.session() as session:
        assert counters.value(session) == before + 1  # a refused delete counts nothing
