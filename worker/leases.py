"""A claimed job's lease kept alive: the state its training thread and its heartbeat thread
share (``JobControl``: progress, pending metric points, a cancel asked for, a lease lost),
the heartbeat loop that renews the lease and carries the points, and the renewal before a
result is handed in."""

from __future__ import annotations

import logging
import threading
import time

from worker.client import Lease, LeaseGone, ServiceClient, Unreachable

log = logging.getLogger("beacon.worker")


class JobControl:
    """State shared by the training thread and the heartbeat thread of one job."""

    def __init__(self):
        self.lock = threading.Lock()
        self.pending: list[dict] = []
        self.progress: float | None = None  # a fraction in [0, 1]; None while unknown
        self.cancel_requested = False
        self.lease_lost = False
        self.started = time.monotonic()
        self.done = threading.Event()

    def add_metrics(self, iteration: int, metrics: dict) -> None:
        with self.lock:
            # plain dicts: a point the service would refuse (NaN) is the heartbeat's problem,
            # refused there and logged, never the training callback's
            self.pending.extend({"name": k, "iteration": iteration, "value": float(v)} for k, v in metrics.items())

    def set_progress(self, iteration: int, total: int) -> None:
        """``iteration`` of ``total``, clamped to [0, 1]; an unknown total (0) reports nothing."""
        if total > 0:
            self.progress = min(max(iteration / total, 0.0), 1.0)

    def take(self, limit: int = 5000) -> list[dict]:
        """The oldest ``limit`` pending points (the service caps one heartbeat's batch)."""
        with self.lock:
            batch, self.pending = self.pending[:limit], self.pending[limit:]
            return batch

    def drop_pending(self) -> None:
        with self.lock:
            self.pending = []

    def give_back(self, batch: list[dict]) -> None:
        with self.lock:
            self.pending = batch + self.pending


def renew(client: ServiceClient, lease: Lease, control: JobControl) -> None:
    """One heartbeat: the lease is renewed before the uploads however short the run was.
    Points not sent yet are dropped: the result's history, which the completion hands in,
    is the run's record of them (the service replaces the live points with it)."""
    control.drop_pending()
    client.heartbeat(lease, control.progress, [])


def heartbeats(client: ServiceClient, lease: Lease, control: JobControl, *, interval: float,
               progress_seconds: float) -> None:
    """Beat every ``interval`` seconds until ``control.done``: the progress and the pending
    points sent, a cancel asked for noted; a lost lease ends the loop (``control.lease_lost``),
    an unreachable service keeps the batch for the next beat. A progress line is logged every
    ``progress_seconds``."""
    logged = time.monotonic()
    while not control.done.wait(interval):
        if control.progress is not None and time.monotonic() - logged >= progress_seconds:
            logged = time.monotonic()
            log.info("job %s: %.0f%% after %.0f s", lease.job_id, 100 * control.progress, logged - control.started)
        batch = control.take()
        try:
            answer = client.heartbeat(lease, control.progress, batch)
            control.cancel_requested = answer.cancel_requested
        except LeaseGone:
            control.lease_lost = True
            return
        except Unreachable as exc:  # service away: keep the batch, try again next beat
            control.give_back(batch)
            log.warning("heartbeat for job %s failed: %s", lease.job_id, exc)
        except Exception as exc:  # refused (4xx): renewing the lease matters more than this batch
            log.error("heartbeat for job %s refused, %d metric points dropped: %s", lease.job_id, len(batch), exc)
