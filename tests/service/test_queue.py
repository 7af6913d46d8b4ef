"""service.queue: each transition moves a job and logs its own event, from the state it left,
once the transaction commits (and not at all if it rolls back). On a migrated SQLite file and
PostgreSQL database; runs queued through the real app, transitions called on a session."""

from __future__ import annotations

import logging
from datetime import timedelta

import pytest
from sqlalchemy import select, update

from beaconlib import JobState
from service import queue
from service.clock import now
from service.errors import LeaseLost
from service.models import Job
from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, submit

LOGGER = "beacon.service"


@pytest.fixture
def db(migrated_url, tmp_path):
    """The app's database with three queued runs of one sweep (max_attempts 2)."""
    with make_client(migrated_url, tmp_path, max_attempts=2) as client:
        assert submit(client, {"spec": SMOKE, "sweep": {"seed": [1, 2, 3]}}).status_code == 201
        yield client.app.state.db


def events(caplog) -> list[tuple[str, dict]]:
    return [(r.event, r.fields) for r in caplog.records if getattr(r, "event", None)]


def take(db, worker="w1") -> queue.Claimed:
    with db.session() as s:
        return queue.claim(s, worker_id=worker, capabilities=[], lease_seconds=60)


def state(db, job_id: int) -> Job:
    with db.session() as s:
        return s.get(Job, job_id)


def test_each_transition_logs_its_own_event(db, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    first = take(db)
    with db.session() as s:
        queue.complete(s, job_id=first.job_id, lease_token=first.lease_token, rmse=0.5)
    second = take(db, "w2")
    with db.session() as s:
        queue.fail(s, job_id=second.job_id, lease_token=second.lease_token, error="oom\ndetail", retryable=True)
    again = take(db, "w3")
    with db.session() as s:
        queue.release(s, job_id=again.job_id, lease_token=again.lease_token)
    with db.session() as s:
        queued = s.scalars(select(Job).where(Job.state == JobState.QUEUED).order_by(Job.id)).all()
        for job in queued:
            queue.cancel(s, job)
    assert state(db, first.job_id).state == JobState.SUCCEEDED and state(db, first.job_id).progress == 1.0
    assert all(state(db, job.id).state == JobState.CANCELLED for job in queued)
    assert events(caplog) == [
        ("job.claimed", {"job_id": first.job_id, "run_id": first.run_id, "worker_id": "w1", "attempt": 1}),
        ("job.completed", {"job_id": first.job_id, "run_id": first.run_id, "worker_id": "w1", "attempt": 1,
                           "rmse": 0.5}),
        ("job.claimed", {"job_id": second.job_id, "run_id": second.run_id, "worker_id": "w2", "attempt": 1}),
        ("job.failed", {"job_id": second.job_id, "run_id": second.run_id, "worker_id": "w2", "attempt": 1,
                        "retry": True, "error": "oom"}),
        ("job.claimed", {"job_id": again.job_id, "run_id": again.run_id, "worker_id": "w3",
                         "attempt": again.attempt}),
        ("job.released", {"job_id": again.job_id, "run_id": again.run_id, "worker_id": "w3"}),
        *(("job.cancelled", {"job_id": job.id, "run_id": job.run_id, "reason": "cancelled while queued"})
          for job in queued),
    ]


def test_a_cancel_of_a_running_job_is_requested_once_then_honoured_by_its_worker(db, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    held = take(db)
    for _ in range(2):  # asked twice: one request
        with db.session() as s:
            queue.cancel(s, s.get(Job, held.job_id))
    with db.session() as s:
        queue.fail(s, job_id=held.job_id, lease_token=held.lease_token, error="stopped", retryable=True)
    assert state(db, held.job_id).state == JobState.CANCELLED
    assert [name for name, _ in events(caplog)] == ["job.claimed", "job.cancel_requested", "job.cancelled"]
    assert events(caplog)[1][1] == {"job_id": held.job_id, "run_id": held.run_id, "worker_id": "w1"}
    assert events(caplog)[2][1]["reason"] == "the worker stopped after a cancel request"


def expire(db, job_id: int) -> None:
    with db.session() as s:
        s.execute(update(Job).where(Job.id == job_id).values(lease_expires_at=now() - timedelta(seconds=1)))


def test_expired_leases_are_requeued_failed_or_cancelled_each_with_its_line(db, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    with db.session() as s:
        jobs = queue.claim_group(s, worker_id="w1", capabilities=[], lease_seconds=60, max_jobs=3)
    assert len(jobs) == 3
    last, asked, plain = jobs
    with db.session() as s:
        s.execute(update(Job).where(Job.id == last.job_id).values(attempts=2))
        s.get(Job, asked.job_id).cancel_requested = True
    for job in jobs:
        expire(db, job.job_id)
    with db.session() as s:
        assert queue.requeue_expired(s) == 3
    with db.session() as s:
        assert queue.requeue_expired(s) == 0  # nothing left to move, nothing logged twice
    assert state(db, last.job_id).state == JobState.FAILED
    assert state(db, asked.job_id).state == JobState.CANCELLED
    assert state(db, plain.job_id).state == JobState.QUEUED and state(db, plain.job_id).lease_owner is None
    moved = {fields["job_id"]: (name, fields) for name, fields in events(caplog) if name != "job.claimed"}
    assert moved == {
        last.job_id: ("job.failed", {"job_id": last.job_id, "run_id": last.run_id, "worker_id": "w1", "attempt": 2,
                                     "retry": False, "error": "lease expired after the last attempt"}),
        asked.job_id: ("job.cancelled", {"job_id": asked.job_id, "run_id": asked.run_id, "worker_id": "w1",
                                         "attempt": 1, "reason": "lease expired after a cancel request"}),
        plain.job_id: ("job.requeued", {"job_id": plain.job_id, "run_id": plain.run_id, "worker_id": "w1",
                                        "attempt": 1, "reason": "lease expired"}),
    }
    claimed = [fields for name, fields in events(caplog) if name == "job.claimed"]
    assert [c["group_size"] for c in claimed] == [3, 3, 3]


def test_a_rolled_back_transition_logs_nothing(db, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    held = take(db)
    with pytest.raises(RuntimeError), db.session() as s:
        queue.complete(s, job_id=held.job_id, lease_token=held.lease_token, rmse=0.1)
        raise RuntimeError("refused after the transition")
    assert state(db, held.job_id).state == JobState.RUNNING
    assert [name for name, _ in events(caplog)] == ["job.claimed"]
    with pytest.raises(LeaseLost), db.session() as s:
        queue.complete(s, job_id=held.job_id, lease_token="not the token", rmse=0.1)
    assert [name for name, _ in events(caplog)] == ["job.claimed"]
