"""What a user can do to runs and experiments, once, for the API's routers and the pages
alike (neither calls the other): each action checks what it may act on, changes it, and
logs its event when the transaction commits. The callers check who is asking."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from beaconlib import JobState, protocol
from service import crud, metric_points, queue
from service.errors import Conflict, NotFound
from service.logs import on_commit
from service.models import Experiment, Job, Run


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
    crud.drop_artifact(session, run_id=run_id, name=protocol.CHECKPOINT_FILE)
    metric_points.clear(session, run_id=run_id)
    session.flush()
    on_commit(session, "run.retried", run_id=run_id, job_id=job.id, was=was)


def delete_run(session: Session, run_id: int) -> None:
    """Delete a run with its job, metric points and artifact rows; gone from every cached
    result at once (``service.counters``)."""
    run = crud.delete_run(session, run_id=run_id)
    on_commit(session, "run.deleted", run_id=run_id, experiment_id=run.experiment_id)


def cancel_experiment(session: Session, experiment_id: int) -> Experiment:
    """Cancel every run of the experiment: queued runs at once, running ones once their
    worker sees the request; finished runs stay."""
    experiment = session.get(Experiment, experiment_id)
    if experiment is None:
        raise NotFound(f"experiment {experiment_id} not found")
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
