"""The queue's views (service.queries.jobs) on both databases: the queued and running jobs
counted (the finished ones never), the running jobs oldest first with what they belong to,
and the next queued jobs in the order claims take them (priority first, then id)."""

from __future__ import annotations

from datetime import timedelta

from service import actions, queries, queue, submission
from service.db import Database
from service.models import Job


def experiment(db: Database, name: str = "e", seeds=(0,), priority: int = 0) -> tuple[int, list[int]]:
    body = {"spec": {"preset": "smoke", "name": name}, "sweep": {"seed": list(seeds)}, "priority": priority}
    with db.session() as session:
        made, _ = submission.submit_experiment(session, body=body, idempotency_key=None, max_attempts=3)
        return made.id, [run.id for run in made.runs]


def claim(db: Database, worker: str = "w"):
    with db.session() as session:
        return queue.claim(session, worker_id=worker, capabilities=[], lease_seconds=300, check_expired=False)


def counts(db: Database) -> dict[str, int]:
    with db.session() as session:
        return queries.jobs.counts(session)


def test_counts_are_of_the_queued_and_running_jobs_only(db):
    assert counts(db) == {"queued": 0, "running": 0}
    _, runs = experiment(db, seeds=range(5))
    assert counts(db) == {"queued": 5, "running": 0}
    done, failed, _running = claim(db), claim(db), claim(db)
    with db.session() as session:
        queue.complete(session, job_id=done.job_id, lease_token=done.lease_token)
        queue.fail(session, job_id=failed.job_id, lease_token=failed.lease_token, error="x", retryable=False)
        actions.cancel_run(session, runs[3])
    assert counts(db) == {"queued": 1, "running": 1}  # succeeded, failed and cancelled not counted


def test_running_lists_the_running_jobs_oldest_first(db):
    first_id, _ = experiment(db, "first", seeds=(0, 1))
    second_id, _ = experiment(db, "second")
    a, b, c = claim(db, "w1"), claim(db, "w2"), claim(db, "w3")
    with db.session() as session:  # the first claimed started last: age, not id, orders them
        jobs = {job.id: job for job in session.query(Job).filter(Job.id.in_([a.job_id, b.job_id, c.job_id]))}
        jobs[a.job_id].started_at = jobs[c.job_id].started_at + timedelta(seconds=1)
        jobs[b.job_id].started_at = jobs[c.job_id].started_at - timedelta(seconds=1)
    with db.session() as session:
        rows = queries.jobs.running(session)
        assert [(job.id, run_id) for job, run_id, *_ in rows] == [(b.job_id, b.run_id), (c.job_id, c.run_id),
                                                                  (a.job_id, a.run_id)]
        assert [(experiment_id, name, map_name) for _, _, experiment_id, name, map_name in rows] == [
            (first_id, "first", "map1"), (second_id, "second", "map1"), (first_id, "first", "map1")]
        assert [job.lease_owner for job, *_ in rows] == ["w2", "w3", "w1"]
        assert len(queries.jobs.running(session, limit=2)) == 2


def test_running_leaves_out_the_queued_and_the_finished(db):
    experiment(db, seeds=(0, 1, 2))
    done, held = claim(db), claim(db)
    with db.session() as session:
        queue.complete(session, job_id=done.job_id, lease_token=done.lease_token)
    with db.session() as session:
        assert [job.id for job, *_ in queries.jobs.running(session)] == [held.job_id]


def test_next_queued_is_the_order_claims_take(db):
    low, _ = experiment(db, "low", seeds=(0, 1), priority=0)
    high, _ = experiment(db, "high", seeds=(0, 1), priority=5)
    middle, _ = experiment(db, "middle", priority=2)
    later_high, _ = experiment(db, "later high", priority=5)
    with db.session() as session:
        rows = queries.jobs.next_queued(session)
        assert [experiment_id for _, _, experiment_id, _ in rows] == [high, high, later_high, middle, low, low]
        assert [job.priority for job, *_ in rows] == [5, 5, 5, 2, 0, 0]
        assert [job.id for job, *_ in queries.jobs.next_queued(session, limit=3)] == [job.id for job, *_ in rows[:3]]
        names = [name for *_, name in rows]
    assert names == ["high", "high", "later high", "middle", "low", "low"]
    order = [(job.id, run_id) for job, run_id, *_ in rows]
    claimed = [claim(db) for _ in order]
    assert [(c.job_id, c.run_id) for c in claimed] == order  # claims take them in the listed order
    with db.session() as session:
        assert queries.jobs.next_queued(session) == []
