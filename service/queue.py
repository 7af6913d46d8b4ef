"""The job queue: claim, heartbeat, complete, fail, release, and lease expiry.

Claims lock one queued row: ``FOR UPDATE SKIP LOCKED`` on PostgreSQL (claimers never wait on
each other), ``BEGIN IMMEDIATE`` on SQLite (one writer at a time). Expired leases go back to
the queue (attempts count claims; past ``max_attempts`` the job fails) on every claim and
from a periodic task, so nothing needs a manual sweep."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import and_, bindparam, func, or_, select, update
from sqlalchemy.orm import Session

from service.clock import now
from service.models import Job


class LeaseLost(Exception):
    """The job is no longer held by this worker (expired, reassigned or finished)."""


def requeue_expired(session: Session) -> int:
    t = now()
    expired = and_(Job.state == "running", Job.lease_expires_at < t)
    failed = session.execute(
        update(Job)
        .where(expired, Job.attempts >= Job.max_attempts)
        .values(state="failed", lease_owner=None, lease_expires_at=None, finished_at=t,
                error="lease expired after the last attempt")
    ).rowcount
    requeued = session.execute(
        update(Job)
        .where(expired, Job.attempts < Job.max_attempts)
        .values(state="queued", lease_owner=None, lease_expires_at=None,
                error="lease expired; requeued")
    ).rowcount
    # a cancel requested while running is honoured once its worker is gone
    session.execute(
        update(Job).where(Job.state == "queued", Job.cancel_requested.is_(True))
        .values(state="cancelled", finished_at=t)
    )
    return failed + requeued


@dataclass(frozen=True)
class Claimed:
    job_id: int
    run_id: int
    attempt: int
    lease_expires_at: datetime


def _claim_statement():
    # built once: a cached statement skips SQLAlchemy's per-call construction and cache-key
    # work, and it runs on the Core connection, not through the ORM's bulk-update path
    jobs = Job.__table__
    best = (
        select(jobs.c.id)
        .where(jobs.c.state == "queued",
               or_(jobs.c.requires.is_(None), jobs.c.requires.in_(bindparam("capabilities", expanding=True))))
        .order_by(jobs.c.priority.desc(), jobs.c.id)
        .limit(1)
        .with_for_update(skip_locked=True)
        .scalar_subquery()
    )
    return (
        update(jobs)
        .where(jobs.c.id == best, jobs.c.state == "queued")
        .values(state="running", attempts=jobs.c.attempts + 1, lease_owner=bindparam("owner"),
                lease_expires_at=bindparam("expires"), error=None,
                started_at=func.coalesce(jobs.c.started_at, bindparam("now", type_=jobs.c.started_at.type)))
        .returning(jobs.c.id, jobs.c.run_id, jobs.c.attempts)
    )


_CLAIM = _claim_statement()


def claim(session: Session, *, worker_id: str, capabilities: list[str], lease_seconds: float,
          check_expired: bool = True) -> Claimed | None:
    """Take the best queued job: one ``UPDATE ... WHERE id = (SELECT ... FOR UPDATE SKIP
    LOCKED) RETURNING`` statement, so a claim is a single round trip on either database."""
    if check_expired:
        requeue_expired(session)
    t = now()
    expires = t + timedelta(seconds=lease_seconds)
    row = session.connection().execute(
        _CLAIM, {"capabilities": capabilities or ["-"], "owner": worker_id, "expires": expires, "now": t}
    ).one_or_none()
    if row is None:
        return None
    return Claimed(job_id=row.id, run_id=row.run_id, attempt=row.attempts, lease_expires_at=expires)


def held_job(session: Session, job_id: int, worker_id: str) -> Job:
    job = session.execute(select(Job).where(Job.id == job_id).with_for_update()).scalar_one_or_none()
    if job is None or job.state != "running" or job.lease_owner != worker_id:
        raise LeaseLost(f"job {job_id} is not held by worker {worker_id!r}")
    return job


def heartbeat(session: Session, *, job_id: int, worker_id: str, progress: float | None, lease_seconds: float) -> Job:
    job = held_job(session, job_id, worker_id)
    job.lease_expires_at = now() + timedelta(seconds=lease_seconds)
    if progress is not None:
        job.progress = min(max(progress, 0.0), 1.0)
    return job


def finish(session: Session, *, job_id: int, worker_id: str, state: str, error: str | None = None) -> Job:
    job = held_job(session, job_id, worker_id)
    _close(job, state, error)
    if state == "succeeded":
        job.progress = 1.0
    return job


def fail(session: Session, *, job_id: int, worker_id: str, error: str, retryable: bool) -> Job:
    job = held_job(session, job_id, worker_id)
    if retryable and job.attempts < job.max_attempts and not job.cancel_requested:
        job.state, job.lease_owner, job.lease_expires_at, job.error = "queued", None, None, error
    else:
        _close(job, "cancelled" if job.cancel_requested else "failed", error)
    return job


def release(session: Session, *, job_id: int, worker_id: str) -> Job:
    """The worker hands the job back (e.g. on SIGTERM): queued again, this claim not counted
    against the attempts limit."""
    job = held_job(session, job_id, worker_id)
    if job.cancel_requested:
        _close(job, "cancelled", None)
        return job
    job.state, job.lease_owner, job.lease_expires_at = "queued", None, None
    job.attempts = max(job.attempts - 1, 0)
    return job


def _close(job: Job, state: str, error: str | None) -> None:
    job.state, job.lease_owner, job.lease_expires_at = state, None, None
    job.finished_at, job.error = now(), error


def cancel(job: Job) -> None:
    if job.state == "queued":
        job.state, job.finished_at = "cancelled", now()
    elif job.state == "running":
        job.cancel_requested = True


def retry(job: Job) -> bool:
    if job.state not in ("failed", "cancelled"):
        return False
    job.state, job.attempts, job.cancel_requested = "queued", 0, False
    job.error, job.finished_at, job.progress = None, None, 0.0
    return True
