"""The queue as its page shows it: the queued and running jobs counted, who holds what, what
comes next. (Claims, leases and a job's transitions are ``service.queue``'s.)"""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from beaconlib import JobState
from service.models import Experiment, Job, MapRecord, Run

QUEUE_STATES = (JobState.QUEUED, JobState.RUNNING)


def counts(session: Session) -> dict[str, int]:
    """The queued and running jobs (the finished ones, most of a lab's, are the experiments
    page's to count: counting them here read every job, 27 ms of each refresh at 100,000)."""
    counts = {str(s): 0 for s in QUEUE_STATES}
    for st, n in session.execute(select(Job.state, func.count()).where(Job.state.in_(QUEUE_STATES))
                                 .group_by(Job.state)):
        counts[str(st)] = n
    return counts


def running(session: Session, limit: int = 200):
    """(job, run id, experiment id, experiment name, map name) of the running jobs, oldest first."""
    return session.execute(
        select(Job, Run.id, Run.experiment_id, Experiment.name, MapRecord.name)
        .join(Run, Run.id == Job.run_id).join(Experiment, Experiment.id == Run.experiment_id)
        .join(MapRecord, MapRecord.id == Run.map_id)
        .where(Job.state == JobState.RUNNING).order_by(Job.started_at, Job.id).limit(limit)).all()


def next_queued(session: Session, limit: int = 20):
    """The next queued jobs in claim order (priority, then id)."""
    return session.execute(
        select(Job, Run.id, Run.experiment_id, Experiment.name)
        .join(Run, Run.id == Job.run_id).join(Experiment, Experiment.id == Run.experiment_id)
        .where(Job.state == JobState.QUEUED).order_by(Job.priority.desc(), Job.id).limit(limit)).all()
