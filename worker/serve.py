"""Serve the queue: claim, run, heartbeat, upload, complete — and drain on SIGTERM.

First SIGTERM/SIGINT: stop claiming; a running job that will not finish within the grace
period checkpoints, uploads the checkpoint and goes back to the queue; exit 0. A second
signal exits at once.

One job's trouble with the service (an upload or completion that failed after all
retries) fails that job as retryable, or leaves it to its lease, and the loop claims on;
only a refused token ends it."""

from __future__ import annotations

import logging
import os
import signal
import socket
import tempfile
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from functools import partial
from pathlib import Path
from typing import TypeVar

import torch
from pydantic import ValidationError

from beaconlib import (
    BeaconLabError,
    Cancelled,
    ExperimentSpec,
    FloorPlan,
    JobState,
    Outcome,
    Survey,
    format_validation_error,
    from_dict,
    group_specs,
    parse_spec,
    protocol,
)
from worker.client import AuthRefused, ClientError, Lease, LeaseGone, ServiceClient, Unreachable
from worker.datasets import load_job_survey
from worker.leases import JobControl, heartbeats, renew
from worker.runner import (
    CheckpointError,
    Ended,
    GroupRun,
    RunHooks,
    load_checkpoint,
    run_alone,
    run_group_specs,
)

log = logging.getLogger("beacon.worker")
T = TypeVar("T")


class Handed(StrEnum):
    """How a claimed job left this worker (what ``process`` returns): what the service was
    told, or why it was told nothing."""

    SUCCEEDED = "succeeded"  # its result handed in
    FAILED = "failed"  # failed (retryable or not: the service decides whether it runs again)
    CANCELLED = "cancelled"  # stopped on request, told as a failure that is not retried
    RELEASED = "released"  # checkpointed and handed back to the queue (a drain)
    LOST = "lost"  # its lease was gone: nothing to tell
    ABANDONED = "abandoned"  # the service could not be told; the lease expires and requeues it


@dataclass
class _Member:
    """A claimed job ready to run: its lease and controls, spec, map, dataset and checkpoint."""

    claim: protocol.Claim
    lease: Lease
    control: JobControl
    out_dir: Path
    spec: ExperimentSpec
    plan: FloorPlan
    survey: Survey | None
    resume: dict | None
    hooks: RunHooks | None = None
    settled: Handed | None = None  # how it left, once told to the service


def _provenance(member: _Member) -> dict | None:
    """A resumed run says what it resumed from: another attempt's checkpoint is part of how
    the result came about."""
    return {"resumed_from_checkpoint": member.claim.checkpoint_sha256} if member.resume is not None else None


def _partition(members: list[_Member]) -> list[list[_Member]]:
    """Members that can train as one (``beaconlib.group_specs``: one group key, and here one
    map and one starting iteration), each such set a part; every other member a part of its
    own. The claim bounded their number already."""
    starts = [(m.claim.map_id, m.resume["trainer"].get("iteration") if m.resume is not None else 0) for m in members]
    return [[members[i] for i in part] for part in group_specs([m.spec for m in members], also=starts)]


def default_group_size() -> int:
    """How many compatible jobs a worker claims at once unless told: a few on a CPU (two
    cores are busy with one run's matmuls already), many on a GPU (one small run leaves it
    mostly idle)."""
    return 32 if torch.cuda.is_available() else 4


class QueueWorker:
    def __init__(self, client: ServiceClient, *, worker_id: str | None = None, capabilities: list[str] | None = None,
                 device: str | None = None, work_dir: Path | None = None, poll_seconds: float = 2.0,
                 heartbeat_seconds: float = 5.0, grace_seconds: float = 10.0, progress_seconds: float = 30.0,
                 group: int | None = None):
        self.client = client
        self.group = group or default_group_size()  # jobs of one sweep claimed (and trained) together
        self.progress_seconds = progress_seconds  # a log line of a running job's progress this often
        self.worker_id = worker_id or f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.capabilities = (
            capabilities if capabilities is not None else (["cuda"] if torch.cuda.is_available() else [])
        )
        self.device = device
        self.work_dir = Path(work_dir or tempfile.mkdtemp(prefix="beacon-worker-"))
        self.poll_seconds = poll_seconds
        self.heartbeat_seconds = heartbeat_seconds
        self.grace_seconds = grace_seconds
        self.draining = threading.Event()
        self._signals = 0

    # -- signals ----------------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        def handler(signum, _frame):
            self._signals += 1
            if self._signals > 1:
                os._exit(130)
            log.warning("signal %s: draining (a second signal exits at once)", signum)
            self.draining.set()

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    # -- the loop ---------------------------------------------------------------------------
    def serve(self, once: bool = False) -> int:
        """Returns the number of jobs processed. Raises only for a refused token, or (with
        ``once``) when the service cannot be reached to claim (``once``: one claim, which
        may be a group)."""
        done = 0
        log.info("worker %s serving %s (device %s, capabilities %s, groups of up to %d)", self.worker_id,
                 self.client.http.base_url, self.device or "auto", ",".join(self.capabilities) or "none", self.group)
        while not self.draining.is_set():
            try:
                jobs = self.client.claim_group(self.worker_id, self.capabilities, self.group)
            except Unreachable as exc:
                if once:
                    raise
                log.warning("claim failed: %s; trying again in %.0f s", exc, self.poll_seconds)
                self.draining.wait(self.poll_seconds)
                continue
            if not jobs:
                if once:
                    break
                self.draining.wait(self.poll_seconds)
                continue
            if len(jobs) == 1:
                self.process(jobs[0])
            else:
                self.process_group(jobs)
            done += len(jobs)
            if once:
                break
        return done

    def _start(self, claim: protocol.Claim) -> tuple[Lease, JobControl, threading.Thread]:
        lease = Lease.of(claim, self.worker_id)
        log.info("job %s claimed: run %s, %s, attempt %s", claim.job_id, claim.run_id, claim.spec.get("name", "?"),
                 claim.attempt)
        control = JobControl()
        interval = max(0.2, min(self.heartbeat_seconds, claim.lease_seconds / 3))
        beat = threading.Thread(target=heartbeats, args=(self.client, lease, control), daemon=True,
                                kwargs={"interval": interval, "progress_seconds": self.progress_seconds})
        beat.start()
        return lease, control, beat

    def _out_dir(self, claim: protocol.Claim) -> Path:
        return self.work_dir / f"job-{claim.job_id}-attempt-{claim.attempt}"

    def _guarded(self, lease: Lease, step: Callable[[], T]) -> T | Handed:
        """``step()``'s outcome, with trouble reaching the service or around the run turned
        into this job's outcome (only a refused token goes further)."""
        try:
            return step()
        except LeaseGone as exc:
            log.warning("job %s: lease lost (%s); dropping it", lease.job_id, exc)
            return Handed.LOST
        except AuthRefused:
            raise
        except ClientError as exc:
            log.error("job %s: could not report to the service (%s); its lease will expire", lease.job_id, exc)
            return Handed.ABANDONED
        except Exception as exc:  # a worker-side fault around the run: fail this job, keep serving
            log.exception("job %s: worker error", lease.job_id)
            return self._fail(lease, exc, retryable=True)

    def process(self, job: protocol.Claim) -> Handed:
        """Run one claimed job to an outcome: succeeded, failed, cancelled, released, lost or
        abandoned (the service could not be told; the lease expires and requeues it)."""
        lease, control, beat = self._start(job)
        try:
            outcome = self._guarded(lease, lambda: self._run(job, lease, control, self._out_dir(job)))
        finally:
            control.done.set()
            beat.join(timeout=30)
        log.info("job %s finished: %s after %.0f s", job.job_id, outcome, time.monotonic() - control.started)
        return outcome

    def process_group(self, jobs: list[protocol.Claim]) -> list[Handed]:
        """Run claimed jobs of one group: those of one map that can train as one model and
        start at the same iteration (fresh, or resumed from checkpoints of one iteration) in
        groups (``run_group_specs``), any other alone. Every job keeps its own lease,
        heartbeats, checkpoints and outcome: a member that is cancelled, loses its lease or
        fails is settled as it leaves, and the others go on."""
        started = [self._start(job) for job in jobs]
        outcomes: dict[int, Handed] = {}
        members: list[_Member] = []
        try:
            for job, (lease, control, _beat) in zip(jobs, started, strict=True):
                got = self._guarded(lease, partial(self._prepare, job, lease, control, self._out_dir(job)))
                if isinstance(got, _Member):
                    members.append(got)
                else:
                    outcomes[job.job_id] = got
            for part in _partition(members):
                if len(part) == 1:
                    outcomes[part[0].lease.job_id] = self._guarded(part[0].lease, partial(self._run_member, part[0]))
                    continue
                log.info("jobs %s: training as one group", ",".join(str(m.lease.job_id) for m in part))
                for m, ended in zip(part, self._execute_group(part), strict=True):
                    if m.settled is not None:
                        outcomes[m.lease.job_id] = m.settled
                        continue
                    if ended.outcome is Outcome.FAILED and m.resume is not None:
                        ended = self._execute(m)  # alone, where a checkpoint that does not resume is dropped
                    outcomes[m.lease.job_id] = self._guarded(m.lease, partial(self._settle, m, ended))
        finally:
            for _lease, control, beat in started:
                control.done.set()
                beat.join(timeout=30)
        for job, (_lease, control, _beat) in zip(jobs, started, strict=True):
            log.info("job %s finished: %s after %.0f s", job.job_id, outcomes.get(job.job_id, Handed.ABANDONED),
                     time.monotonic() - control.started)
        return [outcomes.get(job.job_id, Handed.ABANDONED) for job in jobs]

    def _execute_group(self, members: list[_Member]) -> list[Ended]:
        """Train ``members`` as one; per member how it ended. A member that
        leaves early because of a cancel, a lost lease or its own failure is settled at once.
        If the group as a whole fails (its shared arithmetic), each member runs alone."""
        for m in members:
            m.hooks.left = partial(self._left, m)
        try:
            return run_group_specs([GroupRun(m.spec, m.out_dir, m.hooks, m.resume, _provenance(m)) for m in members],
                                   plan=members[0].plan, device=self.device)
        except AuthRefused:
            raise
        except Exception as exc:
            log.warning("jobs %s: the group failed as a whole (%s: %s); each runs alone",
                        ",".join(str(m.lease.job_id) for m in members), type(exc).__name__, exc)
            return [self._execute(m) for m in members]

    def _left(self, member: _Member, ended: Ended) -> None:
        """A member left its group early: settle it now when nothing more can come of it (a
        cancel, a lost lease, its own failure); a drain's stop waits for its checkpoint."""
        control = member.control
        failed = ended.outcome is Outcome.FAILED
        if failed or control.cancel_requested or control.lease_lost:
            settled = ended if failed else Ended(Outcome.STOPPED, error=Cancelled())
            member.settled = self._guarded(member.lease, partial(self._settle, member, settled))

    def _fail(self, lease: Lease, exc: BaseException, *, retryable: bool, prefix: str = "") -> Handed:
        """Report ``exc`` (one line, the traceback aside); "abandoned" when that fails too."""
        tb = "".join(traceback.format_exception(exc))
        try:
            self.client.fail(lease, f"{prefix}{type(exc).__name__}: {exc}", retryable=retryable, traceback=tb)
        except AuthRefused:
            raise
        except ClientError as err:
            log.error("job %s: could not report the failure (%s); its lease will expire", lease.job_id, err)
            return Handed.ABANDONED
        return Handed.FAILED

    def _resume(self, job: protocol.Claim, lease: Lease, out_dir: Path) -> dict | None:
        """The job's checkpoint, verified against the claim's checksum and loaded weights-only;
        None (start from scratch) when it is missing, altered or refused."""
        try:
            path = self.client.download_checkpoint(lease, out_dir / "resume.pt")
        except (LeaseGone, AuthRefused, Unreachable):
            raise
        except ClientError as exc:
            log.warning("job %s: checkpoint unavailable (%s); starting from scratch", lease.job_id, exc)
            return None
        try:
            expected = job.checkpoint_sha256
            if not expected:
                raise CheckpointError("the claim gave no checkpoint_sha256 to verify the checkpoint against")
            return load_checkpoint(path, sha256=expected)
        except CheckpointError as exc:
            log.warning("job %s: %s; starting from scratch", lease.job_id, exc)
            return None

    def _prepare(self, job: protocol.Claim, lease: Lease, control: JobControl, out_dir: Path) -> _Member | Handed:
        """The job's spec, map, dataset and checkpoint, or the outcome when they cannot be had."""
        try:
            spec = parse_spec(job.spec)
        except ValidationError as exc:
            self.client.fail(lease, "invalid job: " + "; ".join(format_validation_error(exc).splitlines()),
                             retryable=False)
            return Handed.FAILED
        except BeaconLabError as exc:
            self.client.fail(lease, f"invalid job: {exc}", retryable=False)
            return Handed.FAILED
        try:
            plan = from_dict(self.client.map(job.map_id, job.map_version))
            survey = load_job_survey(self.client, lease, spec)
        except BeaconLabError as exc:
            self.client.fail(lease, f"invalid {'map' if 'survey' not in exc.field else 'dataset'}: {exc}",
                             retryable=False)
            return Handed.FAILED
        except (LeaseGone, AuthRefused, Unreachable):
            raise
        except ClientError as exc:  # e.g. the map changed since the claim: a later claim sees the new one
            return self._fail(lease, exc, retryable=True, prefix="map unavailable: ")
        out_dir.mkdir(parents=True, exist_ok=True)
        resume = self._resume(job, lease, out_dir) if job.checkpoint else None
        member = _Member(job, lease, control, out_dir, spec, plan, survey, resume)
        member.hooks = self._hooks(member)
        return member

    def _hooks(self, member: _Member) -> RunHooks:
        control, lease = member.control, member.lease

        def should_stop() -> bool:
            if control.cancel_requested or control.lease_lost:
                return True
            if self.draining.is_set():
                elapsed = time.monotonic() - control.started
                p = max(control.progress or 0.0, 1e-6)
                eta = elapsed * (1 - p) / p
                return eta > self.grace_seconds
            return False

        def upload_checkpoint(path: Path):
            try:
                self.client.upload(lease, protocol.CHECKPOINT_FILE, path)
            except LeaseGone:
                control.lease_lost = True
            except AuthRefused:
                raise
            except ClientError as exc:  # a missed checkpoint costs a longer resume, not the run
                log.warning("job %s: checkpoint upload failed: %s", lease.job_id, exc)

        return RunHooks(progress=lambda it, total, _m: control.set_progress(it, total), checkpoint=upload_checkpoint,
                        should_stop=should_stop, metrics=control.add_metrics)

    def _run(self, job: protocol.Claim, lease: Lease, control: JobControl, out_dir: Path) -> Handed:
        member = self._prepare(job, lease, control, out_dir)
        return member if isinstance(member, Handed) else self._run_member(member)

    def _run_member(self, member: _Member) -> Handed:
        return self._settle(member, self._execute(member))

    def _execute(self, m: _Member) -> Ended:
        """Run one member alone, to how it ended (a refused token raised on)."""
        ended = run_alone(m.spec, m.out_dir, propagate=(AuthRefused,), plan=m.plan, device=self.device,
                          resume=m.resume, hooks=m.hooks, provenance=_provenance(m), survey=m.survey)
        if ended.outcome is Outcome.FAILED and m.resume is not None:
            # a checkpoint that loads but cannot be resumed (it does not fit the spec, or an
            # earlier holder left nonsense) is discarded like one that fails to load
            log.warning("job %s: the checkpoint could not be resumed (%s: %s); starting from scratch",
                        m.lease.job_id, type(ended.error).__name__, ended.error)
            m.resume = None
            ended = run_alone(m.spec, m.out_dir, propagate=(AuthRefused,), plan=m.plan, device=self.device,
                              hooks=m.hooks, survey=m.survey)
        return ended

    def _settle(self, m: _Member, ended: Ended) -> Handed:
        """Tell the service how the member's run ended: hand in its result, or fail, cancel,
        release or drop its job."""
        job_id, lease, control = m.lease.job_id, m.lease, m.control
        if ended.outcome is Outcome.STOPPED and control.lease_lost:
            log.warning("job %s: lease lost; dropping it", job_id)
            return Handed.LOST
        state = ended.outcome.state(cancel_requested=control.cancel_requested)
        if state is JobState.CANCELLED:
            self.client.fail(lease, "cancelled on request", retryable=False)
            return Handed.CANCELLED
        if state is JobState.QUEUED:
            self.client.release(lease)
            log.warning("job %s: checkpointed and handed back to the queue", job_id)
            return Handed.RELEASED
        if state is JobState.FAILED:  # another attempt tries, unless the failure is the spec's own
            if ended.retryable:
                log.error("job %s failed", job_id, exc_info=ended.error)
            return self._fail(lease, ended.error, retryable=ended.retryable)
        finished = ended.finished
        try:
            renew(self.client, lease, control)
            self.client.upload(lease, protocol.RECORDING_FILE, finished.recording_path)
            if finished.placements_path is not None:
                self.client.upload(lease, protocol.PLACEMENTS_FILE, finished.placements_path)
            self.client.complete(lease, finished.result)  # the service keeps it as the run's result.json
        except (LeaseGone, AuthRefused):
            raise
        except ClientError as exc:
            # retries spent on an unreachable service: another attempt may hand it in; a
            # refusal (4xx: too large, an invalid result) would only be refused again
            log.error("job %s: could not hand in the result: %s", job_id, exc)
            return self._fail(lease, exc, retryable=isinstance(exc, Unreachable),
                              prefix="could not hand in the result: ")
        return Handed.SUCCEEDED
