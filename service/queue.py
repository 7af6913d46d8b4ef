"""The job queue: claim, heartbeat, complete, fail, release, cancel, retry, and lease expiry.

Claims lock one queued row: ``FOR UPDATE SKIP LOCKED`` on PostgreSQL (claimers never wait on
each other), ``BEGIN IMMEDIATE`` on SQLite (one writer at a time). Expired leases go back to
the queue (attempts count claims; past ``max_attempts`` the job fails) on every claim and
from a periodic task, so nothing needs a manual sweep.

Each transition logs its own event (``logs.on_commit``: written once the transaction
commits, dropped if it rolls back), chosen from the state the job left and the one it
entered, with the lease owner it had; callers never pick event names:

    claim, claim_group     queued -> running                 job.claimed
    complete               running -> succeeded              job.completed
    fail                   running -> queued | failed        job.failed (retry true | false)
                           running -> cancelled              job.cancelled
    release                running -> queued                 job.released
                           running -> cancelled              job.cancelled
    requeue_expired        running -> queued                 job.requeued
                           running -> failed                 job.failed
                           running -> cancelled              job.cancelled
    cancel                 queued -> cancelled               job.cancelled
                           running (cancel requested)        job.cancel_requested
    retry                  failed | cancelled -> queued      (none)
"""

from __future__ import annotations

import hmac
import logging
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import bindparam, func, or_, select, update
from sqlalchemy.orm import Session

from beaconlib import JobState
from service import counters
from service.clock import now
from service.errors import LeaseLost
from service.logs import on_commit
from service.models import Job
from service.settings import token_digest  # the same SHA-256 hex digest as bearer tokens
from service.text import LOG_LINE_CHARS, first_line


def new_lease_token() -> tuple[str, str]:
    """(token, its SHA-256): 256 random bits. Only the digest is stored; the token goes to
    the claiming worker alone, so holding it is what proves a lease (the worker id is a
    label anyone reading runs can see)."""
    token = secrets.token_urlsafe(32)
    return token, token_digest(token)


def requeue_expired(session: Session) -> int:
    """Every running job whose lease has expired, locked (in id order, so concurrent sweeps
    cannot deadlock on them), leaves running: failed past its last attempt, cancelled if a
    cancel waited for the worker that is gone, else queued again. The number moved."""
    t = now()
    rows = session.execute(
        select(Job.id, Job.run_id, Job.lease_owner, Job.attempts, Job.max_attempts, Job.cancel_requested)
        .where(Job.state == JobState.RUNNING, Job.lease_expires_at < t)
        .order_by(Job.id).with_for_update()
    ).all()
    if not rows:
        return 0
    unleased = {"lease_owner": None, "lease_expires_at": None, "lease_token_sha256": None}
    failed = [r for r in rows if r.attempts >= r.max_attempts]
    cancelled = [r for r in rows if r.attempts < r.max_attempts and r.cancel_requested]
    requeued = [r for r in rows if r.attempts < r.max_attempts and not r.cancel_requested]
    moves = ((failed, {"state": JobState.FAILED, "finished_at": t, "error": "lease expired after the last attempt"}),
             (cancelled, {"state": JobState.CANCELLED, "finished_at": t, "error": "lease expired; requeued"}),
             (requeued, {"state": JobState.QUEUED, "error": "lease expired; requeued"}))
    for moved, values in moves:
        if moved:
            session.execute(update(Job).where(Job.id.in_([r.id for r in moved])).values(**unleased, **values))
    for row in rows:
        fields = {"job_id": row.id, "run_id": row.run_id, "worker_id": row.lease_owner, "attempt": row.attempts}
        if row in failed:
            on_commit(session, "job.failed", logging.WARNING, **fields, retry=False,
                      error="lease expired after the last attempt")
        elif row in cancelled:
            on_commit(session, "job.cancelled", **fields, reason="lease expired after a cancel request")
        else:
            on_commit(session, "job.requeued", logging.WARNING, **fields, reason="lease expired")
    return len(rows)


@dataclass(frozen=True)
class Claimed:
    job_id: int
    run_id: int
    attempt: int
    lease_expires_at: datetime
    lease_token: str
    group_key: str | None = None


def _claim_statement():
    # built once: a cached statement skips SQLAlchemy's per-call construction and cache-key
    # work, and it runs on the Core connection, not through the ORM's bulk-update path
    jobs = Job.__table__
    best = (
        select(jobs.c.id)
        .where(jobs.c.state == JobState.QUEUED,
               or_(jobs.c.requires.is_(None), jobs.c.requires.in_(bindparam("capabilities", expanding=True))))
        .order_by(jobs.c.priority.desc(), jobs.c.id)
        .limit(1)
        .with_for_update(skip_locked=True)
        .scalar_subquery()
    )
    return (
        update(jobs)
        .where(jobs.c.id == best, jobs.c.state == JobState.QUEUED)
        .values(state=JobState.RUNNING, attempts=jobs.c.attempts + 1, lease_owner=bindparam("owner"),
                lease_token_sha256=bindparam("token_sha256"), lease_expires_at=bindparam("expires"), error=None,
                started_at=func.coalesce(jobs.c.started_at, bindparam("now", type_=jobs.c.started_at.type)))
        .returning(jobs.c.id, jobs.c.run_id, jobs.c.attempts, jobs.c.group_key)
    )


def _members_statement():
    """The group's other queued jobs, best first, locked (``ix_jobs_group``)."""
    jobs = Job.__table__
    return (
        select(jobs.c.id, jobs.c.run_id, jobs.c.attempts)
        .where(jobs.c.state == JobState.QUEUED, jobs.c.group_key == bindparam("group_key"),
               or_(jobs.c.requires.is_(None), jobs.c.requires.in_(bindparam("capabilities", expanding=True))))
        .order_by(jobs.c.priority.desc(), jobs.c.id)
        .limit(bindparam("limit"))
        .with_for_update(skip_locked=True)
    )


def _lease_statement():
    """One member's lease (executed for all members at once: one statement, many rows)."""
    jobs = Job.__table__
    return (
        update(jobs)
        .where(jobs.c.id == bindparam("job_id"), jobs.c.state == JobState.QUEUED)
        .values(state=JobState.RUNNING, attempts=jobs.c.attempts + 1, lease_owner=bindparam("owner"),
                lease_token_sha256=bindparam("token_sha256"), lease_expires_at=bindparam("expires"), error=None,
                started_at=func.coalesce(jobs.c.started_at, bindparam("now", type_=jobs.c.started_at.type)))
    )


_CLAIM = _claim_statement()
_MEMBERS = _members_statement()
_LEASE = _lease_statement()


def claim(session: Session, *, worker_id: str, capabilities: list[str], lease_seconds: float,
          check_expired: bool = True) -> Claimed | None:
    """Take the best queued job: one ``UPDATE ... WHERE id = (SELECT ... FOR UPDATE SKIP
    LOCKED) RETURNING`` statement, so a claim is a single round trip on either database."""
    first = _claim(session, worker_id=worker_id, capabilities=capabilities, lease_seconds=lease_seconds,
                   check_expired=check_expired)
    _claimed(session, [first] if first else [], worker_id)
    return first


def _claim(session: Session, *, worker_id: str, capabilities: list[str], lease_seconds: float,
           check_expired: bool) -> Claimed | None:
    if check_expired:
        requeue_expired(session)
    t = now()
    expires = t + timedelta(seconds=lease_seconds)
    token, digest = new_lease_token()
    row = session.connection().execute(
        _CLAIM, {"capabilities": capabilities or ["-"], "owner": worker_id, "expires": expires, "now": t,
                 "token_sha256": digest}
    ).one_or_none()
    if row is None:
        return None
    return Claimed(job_id=row.id, run_id=row.run_id, attempt=row.attempts, lease_expires_at=expires,
                   lease_token=token, group_key=row.group_key)


def claim_group(session: Session, *, worker_id: str, capabilities: list[str], lease_seconds: float,
                max_jobs: int, check_expired: bool = True) -> list[Claimed]:
    """The best queued job (``claim``) and up to ``max_jobs - 1`` more queued jobs of its group
    key (the same sweep, able to train as one model), each leased on its own with its own
    token: three statements whatever the group's size (the claim, the locked selection of the
    others, one executemany update). [] when nothing is queued."""
    first = _claim(session, worker_id=worker_id, capabilities=capabilities, lease_seconds=lease_seconds,
                   check_expired=check_expired)
    jobs = [] if first is None else _group(session, first, worker_id=worker_id, capabilities=capabilities,
                                            max_jobs=max_jobs)
    _claimed(session, jobs, worker_id)
    return jobs


def _group(session: Session, first: Claimed, *, worker_id: str, capabilities: list[str],
           max_jobs: int) -> list[Claimed]:
    if max_jobs <= 1 or first.group_key is None:
        return [first]
    conn = session.connection()
    rows = conn.execute(_MEMBERS, {"group_key": first.group_key, "capabilities": capabilities or ["-"],
                                   "limit": max_jobs - 1}).all()
    if not rows:
        return [first]
    t = now()
    tokens = [new_lease_token() for _ in rows]
    conn.execute(
        _LEASE,
        [
            {"job_id": row.id, "owner": worker_id, "token_sha256": digest, "expires": first.lease_expires_at, "now": t}
            for row, (_, digest) in zip(rows, tokens, strict=True)
        ],
    )
    return [first, *(Claimed(job_id=row.id, run_id=row.run_id, attempt=row.attempts + 1,
                             lease_expires_at=first.lease_expires_at, lease_token=token, group_key=first.group_key)
                     for row, (token, _) in zip(rows, tokens, strict=True))]


def _claimed(session: Session, jobs: list[Claimed], worker_id: str) -> None:
    grouped = {"group_size": len(jobs)} if len(jobs) > 1 else {}  # named for groups only
    for job in jobs:
        on_commit(session, "job.claimed", job_id=job.job_id, run_id=job.run_id, worker_id=worker_id,
                  attempt=job.attempt, **grouped)


def held_job(session: Session, job_id: int, lease_token: str | None) -> Job:
    """The job, locked, if ``lease_token`` holds its current lease; else ``LeaseLost``."""
    job = session.execute(select(Job).where(Job.id == job_id).with_for_update()).scalar_one_or_none()
    held = (job is not None and job.state == JobState.RUNNING and job.lease_token_sha256 is not None
            and lease_token is not None and hmac.compare_digest(job.lease_token_sha256, token_digest(lease_token)))
    if not held:
        raise LeaseLost(f"job {job_id} is not held by this lease token")
    return job


def heartbeat(session: Session, *, job_id: int, lease_token: str | None, progress: float | None,
              lease_seconds: float) -> Job:
    job = held_job(session, job_id, lease_token)
    job.lease_expires_at = now() + timedelta(seconds=lease_seconds)
    if progress is not None:
        job.progress = min(max(progress, 0.0), 1.0)
    return job


def complete(session: Session, *, job_id: int, lease_token: str | None, rmse: float | None = None) -> Job:
    """running -> succeeded (``rmse``, the result's, is for the event line)."""
    job = held_job(session, job_id, lease_token)
    fields = _left(job)
    _close(job, JobState.SUCCEEDED, None)
    job.progress = 1.0
    on_commit(session, "job.completed", **fields, attempt=job.attempts, rmse=rmse)
    counters.bump(session)  # a new result: the leaderboard's and the recordings' caches move
    return job


def fail(session: Session, *, job_id: int, lease_token: str | None, error: str, retryable: bool) -> Job:
    job = held_job(session, job_id, lease_token)
    fields = {**_left(job), "attempt": job.attempts}
    if job.cancel_requested:
        _close(job, JobState.CANCELLED, error)
        on_commit(session, "job.cancelled", **fields, reason="the worker stopped after a cancel request")
        return job
    if retryable and job.attempts < job.max_attempts:
        _unlease(job)
        job.state, job.error = JobState.QUEUED, error
    else:
        _close(job, JobState.FAILED, error)
    on_commit(session, "job.failed", logging.WARNING, **fields, retry=job.state == JobState.QUEUED,
              error=first_line(error, LOG_LINE_CHARS))
    return job


def release(session: Session, *, job_id: int, lease_token: str | None) -> Job:
    """The worker hands the job back (e.g. on SIGTERM): queued again, this claim not counted
    against the attempts limit."""
    job = held_job(session, job_id, lease_token)
    fields = _left(job)
    if job.cancel_requested:
        _close(job, JobState.CANCELLED, None)
        on_commit(session, "job.cancelled", **fields, reason="released after a cancel request")
        return job
    _unlease(job)
    job.state = JobState.QUEUED
    job.attempts = max(job.attempts - 1, 0)
    on_commit(session, "job.released", **fields)
    return job


def _left(job: Job) -> dict:
    """The event fields of the running job a transition is about to move: who held it."""
    return {"job_id": job.id, "run_id": job.run_id, "worker_id": job.lease_owner}


def _unlease(job: Job) -> None:
    job.lease_owner, job.lease_expires_at, job.lease_token_sha256 = None, None, None


def _close(job: Job, state: JobState, error: str | None) -> None:
    _unlease(job)
    job.state, job.finished_at, job.error = state, now(), error


def cancel(session: Session, job: Job) -> None:
    """A queued job is cancelled at once; a running one is asked to stop (its worker reads
    ``cancel_requested`` from its next heartbeat). A final job is left as it is."""
    fields = {"job_id": job.id, "run_id": job.run_id}
    if job.state == JobState.QUEUED:
        job.state, job.finished_at = JobState.CANCELLED, now()
        on_commit(session, "job.cancelled", **fields, reason="cancelled while queued")
    elif job.state == JobState.RUNNING and not job.cancel_requested:
        job.cancel_requested = True
        on_commit(session, "job.cancel_requested", **fields, worker_id=job.lease_owner)


def retry(job: Job) -> bool:
    if not JobState(job.state).retryable:
        return False
    job.state, job.attempts, job.cancel_requested = JobState.QUEUED, 0, False
    # a retried run starts clean: no earlier attempt's start or finish is shown as its own
    job.error, job.started_at, job.finished_at, job.progress = None, None, None, 0.0
    return True
