"""Serve the queue: claim, run, heartbeat, upload, complete — and drain on SIGTERM.

First SIGTERM/SIGINT: stop claiming; a running job that will not finish within the grace
period checkpoints, uploads the checkpoint and goes back to the queue; exit 0. A second
signal exits at once."""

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
from pathlib import Path

import torch
from pydantic import ValidationError

from beaconlib.errors import BeaconLabError
from beaconlib.experiments import Cancelled
from beaconlib.maps import from_dict
from beaconlib.specs import parse_spec
from worker.client import LeaseLost, ServiceClient
from worker.runner import CHECKPOINT, RunHooks, run_spec

log = logging.getLogger("beacon.worker")


class JobControl:
    """State shared by the training thread and the heartbeat thread of one job."""

    def __init__(self):
        self.lock = threading.Lock()
        self.pending: list[dict] = []
        self.progress = 0.0
        self.cancel_requested = False
        self.lease_lost = False
        self.started = time.monotonic()
        self.done = threading.Event()

    def add_metrics(self, iteration: int, metrics: dict) -> None:
        with self.lock:
            self.pending.extend({"name": k, "iteration": iteration, "value": float(v)} for k, v in metrics.items())

    def take(self) -> list[dict]:
        with self.lock:
            batch, self.pending = self.pending, []
            return batch

    def give_back(self, batch: list[dict]) -> None:
        with self.lock:
            self.pending = batch + self.pending


class QueueWorker:
    def __init__(self, client: ServiceClient, *, worker_id: str | None = None, capabilities: list[str] | None = None,
                 device: str | None = None, work_dir: Path | None = None, poll_seconds: float = 2.0,
                 heartbeat_seconds: float = 5.0, grace_seconds: float = 10.0):
        self.client = client
        self.worker_id = worker_id or f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.capabilities = capabilities if capabilities is not None else (["cuda"] if torch.cuda.is_available() else [])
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
        """Returns the number of jobs processed."""
        done = 0
        while not self.draining.is_set():
            job = self.client.claim(self.worker_id, self.capabilities)
            if job is None:
                if once:
                    break
                self.draining.wait(self.poll_seconds)
                continue
            self.process(job)
            done += 1
            if once:
                break
        return done

    def process(self, job: dict) -> str:
        job_id = job["job_id"]
        control = JobControl()
        beat = threading.Thread(target=self._heartbeats, args=(job_id, control, job["lease_seconds"]), daemon=True)
        beat.start()
        out_dir = self.work_dir / f"job-{job_id}-attempt-{job['attempt']}"
        try:
            outcome = self._run(job, control, out_dir)
        finally:
            control.done.set()
            beat.join(timeout=30)
        return outcome

    def _run(self, job: dict, control: JobControl, out_dir: Path) -> str:
        job_id = job["job_id"]
        try:
            spec = parse_spec(job["spec"])
            plan = from_dict(job["map"])
        except (ValidationError, BeaconLabError) as exc:
            self.client.fail(job_id, self.worker_id, f"invalid job: {exc}", retryable=False)
            return "failed"
        resume = None
        out_dir.mkdir(parents=True, exist_ok=True)
        if job.get("checkpoint"):
            resume = self.client.download_checkpoint(job_id, self.worker_id, out_dir / "resume.pt")
        total = spec.training.iterations

        def progress(iteration, _total, _metrics):
            control.progress = iteration / max(total, 1)

        def should_stop() -> bool:
            if control.cancel_requested or control.lease_lost:
                return True
            if self.draining.is_set():
                elapsed = time.monotonic() - control.started
                p = max(control.progress, 1e-6)
                eta = elapsed * (1 - p) / p
                return eta > self.grace_seconds
            return False

        def upload_checkpoint(path: Path):
            try:
                self.client.upload(job_id, self.worker_id, CHECKPOINT, path)
            except LeaseLost:
                control.lease_lost = True

        hooks = RunHooks(progress=progress, checkpoint=upload_checkpoint, should_stop=should_stop,
                         metrics=control.add_metrics)
        try:
            outcome = run_spec(spec, out_dir, plan=plan, device=self.device, resume=resume, hooks=hooks)
        except Cancelled:
            if control.lease_lost:
                log.warning("job %s: lease lost; dropping it", job_id)
                return "lost"
            if control.cancel_requested:
                self.client.fail(job_id, self.worker_id, "cancelled on request", retryable=False)
                return "cancelled"
            self.client.release(job_id, self.worker_id)
            log.warning("job %s: checkpointed and handed back to the queue", job_id)
            return "released"
        except (BeaconLabError, ValueError) as exc:
            self.client.fail(job_id, self.worker_id, f"{type(exc).__name__}: {exc}", retryable=False)
            return "failed"
        except Exception as exc:  # anything else may be transient: let another attempt try
            log.exception("job %s failed", job_id)
            self.client.fail(job_id, self.worker_id, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}",
                             retryable=True)
            return "failed"
        try:
            self._flush_metrics(job_id, control)
            self.client.upload(job_id, self.worker_id, "recording.rrd", outcome.recording_path)
            self.client.upload(job_id, self.worker_id, "result.json", outcome.result_path)
            self.client.complete(job_id, self.worker_id, outcome.result)
        except LeaseLost:
            log.warning("job %s: lease lost before completion", job_id)
            return "lost"
        return "succeeded"

    def _flush_metrics(self, job_id: int, control: JobControl) -> None:
        batch = control.take()
        if batch:
            self.client.heartbeat(job_id, self.worker_id, control.progress, batch)

    def _heartbeats(self, job_id: int, control: JobControl, lease_seconds: float) -> None:
        interval = max(0.2, min(self.heartbeat_seconds, lease_seconds / 3))
        while not control.done.wait(interval):
            batch = control.take()
            try:
                answer = self.client.heartbeat(job_id, self.worker_id, control.progress, batch)
                control.cancel_requested = bool(answer.get("cancel_requested"))
            except LeaseLost:
                control.lease_lost = True
                return
            except Exception as exc:  # service away: keep the batch, try again next beat
                control.give_back(batch)
                log.warning("heartbeat for job %s failed: %s", job_id, exc)
