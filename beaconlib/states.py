"""The states of a run's job. Shared like the spec and result models: the service stores
and checks them (its database's CHECK constraints are written from this enum), the worker
CLI and the examples read them from the API. Pure standard library.

    queued -> running -> succeeded | failed | cancelled
    running -> queued     (released, retryable failure, or lease expired)
    failed | cancelled -> queued   (a retry)

A run's ``Outcome`` (finished, stopped or failed: how a run, alone or in a group, ended) is
told to the service as a job state by ``Outcome.state``, the one place that maps them.
"""

from __future__ import annotations

from enum import StrEnum

from beaconlib.errors import Cancelled


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def final(self) -> bool:
        """No transition leaves it but a retry (of a failed or cancelled job)."""
        return self in _FINAL

    @property
    def retryable(self) -> bool:
        """A retry may queue it again."""
        return self in (JobState.FAILED, JobState.CANCELLED)


_FINAL = frozenset({JobState.SUCCEEDED, JobState.FAILED, JobState.CANCELLED})


class Outcome(StrEnum):
    """How a run ended, alone or as a member of a group."""

    FINISHED = "finished"  # ran to its end: a result to hand in
    STOPPED = "stopped"  # its callback or stop said so (a cancel, a drain, a lost lease)
    FAILED = "failed"  # its own error ended it

    @classmethod
    def of(cls, ended: object) -> Outcome:
        """What a run's end means: ``False`` or a ``Cancelled`` is a stop, any other
        exception a failure, and anything else (``True``, a result) a finish."""
        if ended is False or isinstance(ended, Cancelled):
            return cls.STOPPED
        if isinstance(ended, BaseException):
            return cls.FAILED
        return cls.FINISHED

    def state(self, *, cancel_requested: bool = False) -> JobState:
        """The state the run's job goes to: a finish succeeds, a failure fails, and a stop
        is a cancel when one was asked for, else the job goes back to the queue (a drain or a
        release, to resume from its checkpoint)."""
        if self is Outcome.STOPPED:
            return JobState.CANCELLED if cancel_requested else JobState.QUEUED
        return JobState.SUCCEEDED if self is Outcome.FINISHED else JobState.FAILED
