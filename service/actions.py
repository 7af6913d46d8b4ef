"""What a user can do to runs and experiments (and a run's files, fetched), once, for the API's routers and the pages
alike (neither calls the other): each action checks what it may act on, changes it, and
logs its event when the transaction commits. The callers check who is asking."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from beaconlib import JobState, protocol
from service import metric_points, queries, queue
from service.artifacts import readable, validate_name
from service.errors import Conflict, Forbidden, NotFound
from service.logs import on_commit
from service.models import Experiment, Job, Run


def artifact_file(session: Session, store, run_id: int, name: str, scopes: frozenset) -> tuple[Path, str]:
    """Where a run's file ``name`` is kept and its content type, for a reader with ``scopes``:
    422 for a name no artifact can have, 403 for a private file (``service.artifacts.readable``:
    one rule for the API and the pages), 404 when the run has no such file."""
    validate_name(name)
    if (why := readable(name, scopes)) is not None:
        raise Forbidden(why)
    artifact = queries.artifacts.named(session, run_id=run_id, name=name)
    if artifact is None:
        raise NotFound(f"run {run_id} has no artifact {name!r}")
    return store.path(artifact.sha256), artifact.content_type


def _job_for_update(session: Session, run_id: int) -> Job:
    job = session.scalar(select(Job).where(Job.run_id == run_id).with_for_update())
    if job is None:
        raise NotFound(f"run {run_id} not found")
    return job


def cancel_run(session: Session, run_id: int) -> None:
    """A queued run is cancelled at once; a running one once its worker sees the request (its
    next heartbeat answers ``cancel_requested``) and stops, or its lease expires. 409 for a
    finished run."""
    job = _job_for_update(session, run_id)
    if JobState(job.state).final:
        raise Conflict(f"run {run_id} is already {job.state}")
    queue.cancel(session, job)
    session.flush()


def retry_run(session: Session, run_id: int) -> None:
    """Queue a failed or cancelled run again with its attempts at 0 (409 otherwise). It starts
    clean: no earlier attempt's checkpoint is trusted to resume from, no earlier attempt's
    points stay in its history, no earlier start or finish is shown as its own."""
    job = _job_for_update(session, run_id)
    was = str(job.state)
    if not queue.retry(job):
        raise Conflict(f"only failed or cancelled runs can be retried; run {run_id} is {job.state}")
    queries.artifacts.drop(session, run_id=run_id, name=protocol.CHECKPOINT_FILE)
    metric_points.clear(session, run_id=run_id)
    session.flush()
    on_commit(session, "run.retried", run_id=run_id, job_id=job.id, was=was)


def delete_run(session: Session, run_id: int) -> None:
    """Delete a run with its job, metric points and artifact rows; gone from every cached
    result at once (``service.counters``)."""
    run = queries.runs.delete(session, run_id=run_id)
    on_commit(session, "run.deleted", run_id=run_id, experiment_id=run.experiment_id)


def cancel_experiment(session: Session, experiment_id: int) -> Experiment:
    """Cancel every run of the experiment: queued runs at once, running ones once their
    worker sees the request; finished runs stay."""
    experiment = queries.experiments.get(session, experiment_id=experiment_id)
    jobs = session.scalars(select(Job).join(Run, Run.id == Job.run_id).where(Run.experiment_id == experiment.id)
                           .with_for_update()).all()
    before = {job.id: (job.state, job.cancel_requested) for job in jobs}
    for job in jobs:
        queue.cancel(session, job)
    session.flush()
    cancelled = sum(job.state == JobState.CANCELLED and before[job.id][0] != JobState.CANCELLED for job in jobs)
    requested = sum(job.cancel_requested and not before[job.id][1] for job in jobs)
    on_commit(session, "experiment.cancelled", experiment_id=experiment.id, cancelled=cancelled,
              cancel_requested=requested)
    return experiment
