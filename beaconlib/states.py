"""The states of a run's job. Shared like the spec and result models: the service stores
and checks them (its database's CHECK constraints are written from this enum), the worker
CLI and the examples read them from the API. Pure standard library.

    queued -> running -> succeeded | failed | cancelled
    running -> queued     (released, retryable failure, or lease expired)
    failed | cancelled -> queued   (a retry)
"""

from __future__ import annotations

from enum import StrEnum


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
