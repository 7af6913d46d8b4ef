"""Experiments data access (service.queries.experiments) on both databases: the API's
newest-first listing with each experiment's run count, the experiments page's rows (its
progress bar's segments, its filters: a name's text taken literally, a job state), one
experiment, and the fingerprint its recording is cached by."""

from __future__ import annotations

from datetime import timedelta

import pytest

from beaconlib import JobState
from service import queries, submission
from service.clock import now
from service.db import Database
from service.errors import NotFound
from service.models import Job
from service.queries.experiments import ExperimentRow

UNFILTERED = {"state": None, "map_id": None, "kind": None, "text": None}


def experiment(db: Database, name: str = "e", seeds=(0,), **spec) -> tuple[int, list[int]]:
    body = {"spec": {"preset": "smoke", "name": name, **spec}, "sweep": {"seed": list(seeds)}}
    with db.session() as session:
        made, _ = submission.submit_experiment(session, body=body, idempotency_key=None, max_attempts=3)
        return made.id, [run.id for run in made.runs]


def set_state(session, run_id: int, state: JobState, progress: float = 0.0) -> None:
    """Put a run's job in ``state`` as the queue would leave it (a lease while running)."""
    job = session.query(Job).filter_by(run_id=run_id).one()
    job.state, job.progress = state, progress
    running = state == JobState.RUNNING
    job.lease_owner = "w" if running else None
    job.lease_token_sha256 = "0" * 64 if running else None
    job.lease_expires_at = now() + timedelta(minutes=5) if running else None
    job.started_at = now()
    job.finished_at = now() if state.final else None


def test_newest_lists_newest_first_with_each_experiments_runs_counted(db):
    three, _ = experiment(db, "three", seeds=(0, 1, 2))
    emptied, (only,) = experiment(db, "emptied")
    one, _ = experiment(db, "one")
    with db.session() as session:
        queries.runs.delete(session, run_id=only)  # an experiment whose runs are all deleted stays
    with db.session() as session:
        rows, total = queries.experiments.newest(session, limit=10, offset=0)
        assert total == 3
        assert [(e.id, e.name, n) for e, n in rows] == [(one, "one", 1), (emptied, "emptied", 0), (three, "three", 3)]
        second, total = queries.experiments.newest(session, limit=2, offset=1)
        assert [(e.id, n) for e, n in second] == [(emptied, 0), (three, 3)] and total == 3
        assert queries.experiments.newest(session, limit=10, offset=3) == ([], 3)


def test_get_an_experiment_or_not_found(db):
    made, runs = experiment(db, "got", seeds=(0, 1))
    with db.session() as session:
        got = queries.experiments.get(session, experiment_id=made)
        assert got.name == "got" and [run.id for run in got.runs] == runs
        with pytest.raises(NotFound):
            queries.experiments.get(session, experiment_id=made + 1)


def test_a_rows_segments_are_its_finished_runs_by_outcome_then_the_running_ones_progress():
    row = ExperimentRow(1, "e", None, counts={"queued": 4, "running": 2, "succeeded": 2, "failed": 1, "cancelled": 1},
                        running=[(7, 0.5), (8, 0.25)])
    assert row.total == 10
    assert row.segments == [("succeeded", pytest.approx(0.2)), ("failed", pytest.approx(0.1)),
                            ("cancelled", pytest.approx(0.1)), ("running", pytest.approx(0.075))]
    assert row.done_fraction == pytest.approx((2 + 1 + 1 + 0.75) / 10)


def test_a_row_leaves_out_empty_segments_and_an_empty_row_is_not_done():
    queued = ExperimentRow(1, "e", None, counts={"queued": 3})
    assert (queued.total, queued.segments, queued.done_fraction) == (3, [], 0.0)
    done = ExperimentRow(2, "e", None, counts={"succeeded": 2})
    assert done.segments == [("succeeded", 1.0)] and done.done_fraction == 1.0
    empty = ExperimentRow(3, "e", None)
    assert (empty.total, empty.segments, empty.done_fraction) == (0, [], 0.0)


def test_page_counts_each_experiments_runs_by_state_with_the_running_ones_progress(db):
    made, (a, b, c, d) = experiment(db, "mixed", seeds=(0, 1, 2, 3))
    with db.session() as session:
        set_state(session, a, JobState.SUCCEEDED, 1.0)
        set_state(session, b, JobState.RUNNING, 0.4)
        set_state(session, c, JobState.CANCELLED)
    with db.session() as session:
        (row,), total = queries.experiments.page(session, **UNFILTERED, limit=10, offset=0)
        assert (row.id, row.name, total) == (made, "mixed", 1)
        assert row.counts == {"succeeded": 1, "running": 1, "cancelled": 1, "queued": 1}
        assert row.running == [(b, pytest.approx(0.4))]
        assert (row.kinds, row.maps, row.preset, row.swept) == (["localization"], ["map1"], "smoke", ["seed"])
        assert row.done_fraction == pytest.approx((2 + 0.4) / 4)


def test_the_text_filter_takes_percent_and_underscore_literally(db):
    names = ["a_b", "axb", "50% done", "500 done", "back\\slash", "backslash", "Mixed Case"]
    ids = {name: experiment(db, name)[0] for name in names}

    def found(text):
        with db.session() as session:
            rows, total = queries.experiments.page(session, **{**UNFILTERED, "text": text}, limit=50, offset=0)
        assert total == len(rows)
        return {row.name for row in rows}

    assert found("a_b") == {"a_b"}
    assert found("_") == {"a_b"}
    assert found("0%") == {"50% done"}
    assert found("%") == {"50% done"}
    assert found("k\\s") == {"back\\slash"}
    assert found("mixed case") == {"Mixed Case"}  # case-insensitive on both databases
    assert found("done") == {"50% done", "500 done"}
    assert found("nothing like it") == set()
    assert found(None) == set(ids)


def test_the_state_filter_lists_the_experiments_with_a_run_in_that_state(db):
    # no more runs in any one state than there are experiments: the matching runs are listed
    # (the next test has more, where each experiment is asked instead)
    many, _ = experiment(db, "many", seeds=(0, 1, 2))
    lone, (l1,) = experiment(db, "lone")
    busy, (b1, b2) = experiment(db, "busy", seeds=(0, 1))
    with db.session() as session:
        set_state(session, b1, JobState.RUNNING, 0.5)
        set_state(session, b2, JobState.FAILED)
        set_state(session, l1, JobState.SUCCEEDED, 1.0)

    def found(state):
        with db.session() as session:
            rows, total = queries.experiments.page(session, **{**UNFILTERED, "state": state}, limit=50, offset=0)
        return [row.id for row in rows], total

    assert found("queued") == ([many], 1)
    assert found("running") == ([busy], 1)
    assert found("failed") == ([busy], 1)
    assert found("succeeded") == ([lone], 1)
    assert found("cancelled") == ([], 0)
    assert found(None) == ([busy, lone, many], 3)
    with db.session() as session:  # the other filters with it: every run filter holds for one run
        assert queries.experiments.page(session, **{**UNFILTERED, "state": "running", "kind": "survey"},
                                        limit=50, offset=0) == ([], 0)
        rows, total = queries.experiments.page(session, **{**UNFILTERED, "state": "queued", "map_id": 1},
                                               limit=50, offset=0)
        assert ([row.id for row in rows], total) == ([many], 1)


def test_the_state_filter_when_more_runs_match_than_there_are_experiments(db):
    first, runs = experiment(db, "first", seeds=(0, 1, 2, 3))
    second, _ = experiment(db, "second", seeds=(0, 1, 2))
    finished, (f1,) = experiment(db, "finished")
    with db.session() as session:
        set_state(session, f1, JobState.SUCCEEDED, 1.0)
        for run_id in runs[:3]:
            set_state(session, run_id, JobState.RUNNING, 0.1)
    with db.session() as session:
        rows, total = queries.experiments.page(session, **{**UNFILTERED, "state": "queued"}, limit=50, offset=0)
        assert ([row.id for row in rows], total) == ([second, first], 2)  # 4 queued runs, 3 experiments
        rows, total = queries.experiments.page(session, **{**UNFILTERED, "state": "queued"}, limit=1, offset=1)
        assert ([row.id for row in rows], total) == ([first], 2)
        assert queries.experiments.page(session, **{**UNFILTERED, "state": "queued"}, limit=1, offset=2) == ([], 2)


def test_the_recording_fingerprint_moves_when_a_jobs_state_does(db):
    made, (_, b) = experiment(db, "rec", seeds=(0, 1))
    _, (o1,) = experiment(db, "other")

    def fingerprint():
        with db.session() as session:
            return queries.experiments.recording_fingerprint(session, experiment_id=made, max_runs=10)

    before = fingerprint()
    assert fingerprint() == before  # nothing changed, nothing moved
    with db.session() as session:
        set_state(session, o1, JobState.RUNNING, 0.5)  # another experiment's run
    assert fingerprint() == before
    with db.session() as session:
        set_state(session, b, JobState.RUNNING)
    running = fingerprint()
    assert running != before
    with db.session() as session:
        set_state(session, b, JobState.FAILED)
    assert fingerprint() not in (before, running)
    with db.session() as session:
        first_only = queries.experiments.recording_fingerprint(session, experiment_id=made, max_runs=1)
        set_state(session, b, JobState.SUCCEEDED, 1.0)  # past max_runs: not in the recording
    with db.session() as session:
        assert queries.experiments.recording_fingerprint(session, experiment_id=made, max_runs=1) == first_only
