"""``beacon-lab slurm``: workers on a Slurm cluster, as one sbatch job array.

Each array task is one ``beacon-worker serve`` process (``exec``'d by the batch script, so it
is the process Slurm signals) with its own CPU threads, GPUs and scratch folder. The worker
token never appears on a command line or in the job's environment: it is read at start from
a file only its owner can read (``--token-file``, or one this command writes with mode 0600
from ``BEACON_TOKEN``), and sbatch is run without ``BEACON_TOKEN`` in its environment (Slurm
copies the submitter's environment into its state files). The file must be readable on the
compute nodes (a shared home or project folder).

``--signal B:TERM@<lead>`` has Slurm send SIGTERM to the worker ``lead`` seconds before the
time limit (Slurm may send it up to a minute early: it checks limits about once a minute).
The worker drains as on any SIGTERM: it stops claiming, finishes a job that ends within
half the lead, or uploads a checkpoint and hands the job back, and exits 0, so the array
task ends COMPLETED, not TIMEOUT, and another worker resumes the job. ``scancel`` sends
SIGTERM first too (then SIGKILL after the cluster's ``KillWait``): the same drain."""

from __future__ import annotations

import os
import re
import shlex
import stat
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

TOKEN_ENV = "BEACON_TOKEN"
# Slurm's --time formats: minutes, minutes:seconds, hours:minutes:seconds, days-hours,
# days-hours:minutes, days-hours:minutes:seconds
_TIME = re.compile(r"^(?:(?P<days>\d+)-(?P<dh>\d+)(?::(?P<dm>\d+)(?::(?P<ds>\d+))?)?"
                   r"|(?P<a>\d+)(?::(?P<b>\d+)(?::(?P<c>\d+))?)?)$")


class LaunchError(ValueError):
    """A launch that cannot be made as asked; the message names the option."""


def time_limit_seconds(value: str) -> int:
    """Seconds in a Slurm ``--time`` value (``90``, ``1:30:00``, ``2-00:00:00``, ...)."""
    m = _TIME.match(value.strip())
    if m is None:
        raise LaunchError(f"--time {value!r}: not a Slurm time (minutes, MM:SS, HH:MM:SS or D-HH:MM:SS)")
    if m["days"] is not None:
        seconds = int(m["days"]) * 86400 + int(m["dh"]) * 3600 + int(m["dm"] or 0) * 60 + int(m["ds"] or 0)
    elif m["c"] is not None:
        seconds = int(m["a"]) * 3600 + int(m["b"]) * 60 + int(m["c"])
    elif m["b"] is not None:
        seconds = int(m["a"]) * 60 + int(m["b"])
    else:
        seconds = int(m["a"]) * 60
    if seconds <= 0:
        raise LaunchError(f"--time {value!r}: must be more than zero")
    return seconds


@dataclass
class SlurmLaunch:
    """What one ``beacon-lab slurm`` submits: ``count`` workers as an array."""

    api: str
    token_file: Path
    count: int = 1
    partition: str | None = None
    gpus: int = 0
    threads: int = 1
    time_limit: str = "04:00:00"
    signal_lead: int = 120  # seconds before the time limit that the worker gets SIGTERM
    name: str = "beacon-worker"
    log_dir: Path = Path("slurm-logs")
    work_dir: str = "${TMPDIR:-/tmp}/beacon-worker-${SLURM_JOB_ID}"
    group: int | None = None
    heartbeat: float | None = None
    worker_command: list[str] = field(default_factory=lambda: [sys.executable, "-m", "worker"])
    sbatch_args: list[str] = field(default_factory=list)

    def check(self) -> None:
        if self.count < 1:
            raise LaunchError(f"--count {self.count}: at least one worker")
        if self.gpus < 0 or self.threads < 1:
            raise LaunchError("--gpus must be 0 or more and --threads 1 or more")
        limit = time_limit_seconds(self.time_limit)
        if not 0 < self.signal_lead < limit:
            raise LaunchError(f"--signal-lead {self.signal_lead}: must be between 0 and the time limit "
                              f"({limit} s) so the worker can hand its job back before Slurm stops it")
        for arg in self.sbatch_args:
            if not arg.startswith("-") or any(c in arg for c in "\r\n"):
                raise LaunchError(f"--sbatch-arg {arg!r}: one sbatch option on one line, e.g. --account=lab")
        if not re.match(r"^https?://", self.api):
            raise LaunchError(f"--api {self.api!r}: an http:// or https:// URL the compute nodes can reach")
        # every option that enters the script: a control character (a newline above all) would
        # end its line and start a shell line of the caller's choosing
        for option, value in (("--api", self.api), ("--name", self.name), ("--log-dir", str(self.log_dir)),
                              ("--partition", self.partition or ""), ("--time-limit", self.time_limit),
                              ("--token-file", str(self.token_file)), ("--work-dir", self.work_dir)):
            if any(ord(c) < 32 or ord(c) == 127 for c in value):
                raise LaunchError(f"{option} {value!r}: control characters (a newline, a tab) are not allowed")

    @property
    def worker_grace(self) -> int:
        """The worker's ``--grace``: finish a job that ends within half the lead; the other
        half is for the checkpoint's upload and the hand-back."""
        return self.signal_lead // 2

    def script(self) -> str:
        """The sbatch script (no secret in it: the token is read from ``token_file``)."""
        self.check()
        q = shlex.quote
        directives = [f"--job-name={self.name}", f"--array=0-{self.count - 1}", "--ntasks=1",
                      f"--cpus-per-task={self.threads}", f"--time={self.time_limit}",
                      f"--signal=B:TERM@{self.signal_lead}",
                      f"--output={self.log_dir.resolve() / '%x-%A_%a.log'}"]
        if self.partition:
            directives.append(f"--partition={self.partition}")
        if self.gpus:
            directives.append(f"--gres=gpu:{self.gpus}")
        directives += self.sbatch_args
        serve = [*self.worker_command, "serve", "--api", self.api, "--threads", str(self.threads),
                 "--grace", str(self.worker_grace)]
        if self.gpus:
            serve += ["--device", "cuda"]
        if self.group is not None:
            serve += ["--group", str(self.group)]
        if self.heartbeat is not None:
            serve += ["--heartbeat", str(self.heartbeat)]
        command = " ".join(q(a) for a in serve)
        lines = ["#!/bin/bash", "# Beacon Lab workers (beacon-lab slurm): one beacon-worker serve per array task",
                 *(f"#SBATCH {d}" for d in directives),
                 "set -euo pipefail",
                 "# the worker token: from a file only its owner reads, never on a command line",
                 f"{TOKEN_ENV}=\"$(cat {q(str(self.token_file))})\"",
                 f"export {TOKEN_ENV}",
                 f"WORK_DIR=\"{self.work_dir}\"",
                 "mkdir -p \"$WORK_DIR\"",
                 "# exec: the worker is the process Slurm signals (SIGTERM before the time limit, on scancel)",
                 f"exec {command} \\",
                 "    --worker-id \"slurm-${SLURM_ARRAY_JOB_ID}-${SLURM_ARRAY_TASK_ID}\" --work-dir \"$WORK_DIR\""]
        return "\n".join(lines) + "\n"


def write_token_file(folder: Path, token: str) -> Path:
    """A new file holding ``token``, mode 0600 from its creation (never readable by others)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"worker-token-{int(time.time())}-{os.getpid()}"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token.strip() + "\n")
    return path


def check_token_file(path: Path) -> Path:
    """``path`` as given by ``--token-file``: it exists, holds something and only its owner can
    read it (a token others can read is refused, as ssh refuses such a key)."""
    try:
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):  # a FIFO or a device would hang or never end the read
            raise LaunchError(f"--token-file {path}: not a regular file")
        text = path.read_text().strip()
    except OSError as exc:
        raise LaunchError(f"--token-file {path}: cannot be read ({exc.strerror})") from None
    if stat.S_IMODE(mode) & 0o077:
        raise LaunchError(f"--token-file {path}: readable by others (mode {stat.S_IMODE(mode):o}); chmod 600 it")
    if not text:
        raise LaunchError(f"--token-file {path}: empty")
    return path.resolve()


def submit(launch: SlurmLaunch, script_dir: Path) -> str:
    """Write the script beside the logs and ``sbatch`` it; the array's job id. sbatch runs
    without ``BEACON_TOKEN`` in its environment (Slurm stores the environment it is given)."""
    script = launch.script()
    launch.log_dir.mkdir(parents=True, exist_ok=True)
    script_dir.mkdir(parents=True, exist_ok=True)
    path = script_dir / f"{launch.name}-{int(time.time())}-{os.getpid()}.sbatch"
    path.write_text(script)
    env = {k: v for k, v in os.environ.items() if k != TOKEN_ENV}
    try:
        res = subprocess.run(["sbatch", "--parsable", str(path)], env=env, capture_output=True, text=True,
                             timeout=120)
    except FileNotFoundError:
        raise LaunchError("sbatch not found: run this on a Slurm login node (or use --dry-run)") from None
    if res.returncode != 0:
        raise LaunchError(f"sbatch refused the script {path}: {res.stderr.strip() or res.stdout.strip()}")
    return res.stdout.strip().split(";")[0]
