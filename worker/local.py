"""``beacon-lab up`` / ``down`` / ``status``: a local service on SQLite and N workers, as
background processes, in one command.

Everything lives in one folder, ``$BEACON_HOME`` (default ``~/.beacon-lab``): the
database, the artifacts, the processes' logs, ``local.json`` (the API's address and the
processes' ids) and ``token``, a submit token made for this service (mode 0600). The
client commands (``beacon-worker submit``, ``maps``, ``runs``) take their ``--api`` and
``--token`` from there when neither the option nor ``BEACON_API`` / ``BEACON_TOKEN`` gives
one, so after ``up`` they need no options at all. The workers get a worker token of their
own; the service is given only the tokens' SHA-256 digests."""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import httpx

from worker.client import Paths
from worker.threads import CHOSEN

DEFAULT_API = "http://127.0.0.1:8000"
STATE_FILE, TOKEN_FILE = "local.json", "token"


def home() -> Path:
    return Path(os.environ.get("BEACON_HOME") or Path.home() / ".beacon-lab")


@dataclass
class LocalService:
    """What ``up`` started: the API's address and the process ids (``local.json``)."""

    api: str
    service_pid: int
    worker_pids: list[int]
    started: float

    @classmethod
    def read(cls, folder: Path | None = None) -> LocalService | None:
        path = (folder or home()) / STATE_FILE
        try:
            return cls(**json.loads(path.read_text()))
        except (OSError, ValueError, TypeError):
            return None

    def write(self, folder: Path) -> None:
        (folder / STATE_FILE).write_text(json.dumps(asdict(self), indent=1))

    def alive(self) -> list[int]:
        return [pid for pid in (self.service_pid, *self.worker_pids) if _ours(pid)]


def default_api(api: str | None) -> str:
    """``--api`` / ``BEACON_API``, else the local service's address, else 127.0.0.1:8000."""
    if api:
        return api
    local = LocalService.read()
    return local.api if local is not None else DEFAULT_API


def default_token(token: str | None) -> str | None:
    """``--token`` / ``BEACON_TOKEN``, else the local service's submit token, else none."""
    if token:
        return token
    try:
        return (home() / TOKEN_FILE).read_text().strip() or None
    except OSError:
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _ours(pid: int) -> bool:
    """``pid`` is alive and still one of the processes ``up`` starts (``python -m service``
    or ``-m worker``): a stale ``local.json`` after a reboot must not make ``down`` signal
    whatever process now has that id. Where /proc is missing, alive is all it can tell."""
    if not _alive(pid):
        return False
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return not Path("/proc").is_dir()
    return any(a == b"-m" and b in (b"service", b"worker") for a, b in zip(args, args[1:], strict=False))


def _free_port(preferred: int) -> int:
    for port in (preferred, 0):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise OSError("no free port")


def _write_private(path: Path, text: str) -> None:
    """A file only its owner can read (created 0600, never world-readable in between)."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def _digest(token: str) -> str:
    return "sha256:" + hashlib.sha256(token.encode()).hexdigest()


def _spawn(args: list[str], log: Path, env: dict) -> subprocess.Popen:
    with open(log, "ab") as out:
        return subprocess.Popen([sys.executable, *args], stdout=out, stderr=subprocess.STDOUT, env=env,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def shared_threads(workers: int) -> int | None:
    """Threads per local worker when nobody chose a count: the CPUs shared out, so ``--workers
    2`` on two cores runs two one-thread workers rather than two that each claim both. None
    (each worker's own default, worker/threads.py) for one worker or a count the caller set."""
    count, source = CHOSEN
    if workers < 2 or source != "cpus":
        return None
    return max(1, count // workers)


def start(workers: int = 1, port: int = 8000, threads: int | None = None, timeout: float = 120.0,
          on_wait=None) -> tuple[LocalService, str]:
    """Start the service and ``workers`` workers; returns the record and the submit token.
    Refuses (``RuntimeError``) when one is running already or the service does not come up."""
    folder = home()
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)  # the database and logs are the user's alone
    running = LocalService.read(folder)
    if running is not None and running.alive():
        raise RuntimeError(f"a local service is already running at {running.api} (beacon-lab down stops it)")
    submit_token, worker_token = secrets.token_urlsafe(32), secrets.token_urlsafe(32)
    port = _free_port(port)
    api = f"http://127.0.0.1:{port}"
    env = {**os.environ, "BEACON_DATABASE_URL": f"sqlite:///{folder / 'beacon-lab.db'}",
           "BEACON_ARTIFACT_DIR": str(folder / "artifacts"), "BEACON_PORT": str(port), "BEACON_HOST": "127.0.0.1",
           "BEACON_TOKENS": json.dumps({_digest(submit_token): ["submit"], _digest(worker_token): ["worker"]})}
    service = _spawn(["-m", "service", "serve"], folder / "service.log", env)
    try:
        _wait_healthy(api, service, timeout, on_wait)
    except RuntimeError:
        _stop([service.pid], 10)
        raise
    worker_env = {**os.environ, "BEACON_API": api, "BEACON_TOKEN": worker_token}
    worker_env.pop("BEACON_TOKENS", None)
    args = ["-m", "worker", "serve", "--work-dir", str(folder / "scratch")]
    threads = threads or shared_threads(workers)
    if threads:
        args += ["--threads", str(threads)]
    procs = [_spawn([*args, "--worker-id", f"local-{i + 1}"], folder / f"worker-{i + 1}.log", worker_env)
             for i in range(workers)]
    record = LocalService(api=api, service_pid=service.pid, worker_pids=[p.pid for p in procs], started=time.time())
    record.write(folder)
    _write_private(folder / TOKEN_FILE, submit_token + "\n")
    return record, submit_token


def _wait_healthy(api: str, proc: subprocess.Popen, timeout: float, on_wait) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the service exited with code {proc.returncode}; see {home() / 'service.log'}")
        try:
            if httpx.get(api + Paths.HEALTH, timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if on_wait:
            on_wait(deadline - time.monotonic())
        time.sleep(0.2)
    raise RuntimeError(f"the service did not answer within {timeout:.0f} s; see {home() / 'service.log'}")


def _stop(pids: list[int], timeout: float) -> list[int]:
    """SIGTERM each (workers checkpoint and hand their jobs back), then SIGKILL what is
    left after ``timeout`` seconds; returns the ids that had to be killed."""
    pids = [pid for pid in pids if _ours(pid)]
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_ours(p) for p in pids):
        _reap(pids)
        time.sleep(0.1)
    killed = [p for p in pids if _ours(p)]
    for pid in killed:
        os.kill(pid, signal.SIGKILL)
    _reap(pids)
    return killed


def _reap(pids: list[int]) -> None:
    """Collect the exit status of children of this process (``up`` and ``down`` in one
    process, as in tests); others' processes are reaped by their own parent."""
    for pid in pids:
        try:
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass


def stop(timeout: float = 60.0) -> LocalService | None:
    """Stop what ``up`` started: the workers first (they drain), then the service."""
    folder = home()
    record = LocalService.read(folder)
    if record is None:
        return None
    _stop(record.worker_pids, timeout)
    _stop([record.service_pid], 15)
    (folder / STATE_FILE).unlink(missing_ok=True)
    (folder / TOKEN_FILE).unlink(missing_ok=True)
    return record
