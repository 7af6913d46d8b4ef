"""The shared actions (service.actions) on a real database, without HTTP: what each may act
on, what it changes, the event it logs on commit, and the results counter it moves."""

from __future__ import annotations

import logging

import pytest

from beaconlib import JobState
from service import actions, counters, queue, submission
from service.db import Database
from service.errors import Conflict, NotFound
from service.models import Job, Run


def _experiment(db: Database, seeds=(0, 1)) -> list[int]:
    with db.session() as session:
        experiment, _ = submission.submit_experiment(
            session,
            body={"spec": {"preset": "smoke"}, "sweep": {"seed": list(seeds)}},
            idempotency_key=None,
            max_attempts=3,
        )
        return [run.id for run in experiment.runs]


def _state(db: Database, run_id: int) -> JobState:
    with db.session() as session:
        return JobState(session.query(Job).filter_by(run_id=run_id).one().state)


def test_cancel_then_retry_a_run_and_what_each_refuses(db, caplog):
    first, _ = _experiment(db)
    with db.session() as session:
        actions.cancel_run(session, first)
    assert _state(db, first) is JobState.CANCELLED
    with db.session() as session, pytest.raises(Conflict, match="already cancelled"):
        actions.cancel_run(session, first)
    with caplog.at_level(logging.INFO, logger="beacon.service"), db.session() as session:
        actions.retry_run(session, first)
    assert _state(db, first) is JobState.QUEUED
    (fields,) = [r.fields for r in caplog.records if getattr(r, "event", None) == "run.retried"]
    assert fields["run_id"] == first and fields["was"] == "cancelled"
    with db.session() as session, pytest.raises(Conflict, match="only failed or cancelled"):
        actions.retry_run(session, first)
    with db.session() as session, pytest.raises(NotFound):
        actions.cancel_run(session, 999_999)


def test_cancelling_an_experiment_cancels_the_queued_and_asks_the_running(db):
    first, second = _experiment(db)
    with db.session() as session:
        claimed = queue.claim_group(session, worker_id="w", capabilities=[], lease_seconds=60, max_jobs=1,
                                    check_expired=False)
    assert [c.run_id for c in claimed] == [first]
    with db.session() as session:
        experiment = session.get(Run, first).experiment_id
        actions.cancel_experiment(session, experiment)
    assert _state(db, second) is JobState.CANCELLED
    with db.session() as session:
        job = session.query(Job).filter_by(run_id=first).one()
        assert job.state == JobState.RUNNING and job.cancel_requested


def test_deleting_a_run_moves_the_results_counter(db):
    first, _ = _experiment(db)
    with db.session() as session:
        before = counters.value(session)
    with db.session() as session:
        actions.delete_run(session, first)
    with db.session() as session:
        assert counters.value(session) == before + 1
    with db.session() as session, pytest.raises(NotFound):
        actions.delete_run(session, first)
