"""`make demo`: start the service on SQLite, start one worker, submit the main comparison
(learned placement on map1 vs the best hand-crafted layout with learned inference and with
kNN), follow progress, print the table and the recordings, stop what it started.

Knobs (environment variables):

- DEMO_ITERATIONS (default 6000): training is shortened to this many iterations so the demo
  ends in minutes on two cores; `make reproduce` runs the full quick preset.
- DEMO_PRESET (default: none, the specs' own, i.e. quick): a preset for every spec; smoke
  makes the demo take about a minute (tests).
- DEMO_KNN_STEP (default: none, the spec's 0.003): the kNN fingerprint grid step; the
  default database takes minutes to build on two cores, one at 0.02 seconds (tests).
- DEMO_OUT (default demo-out/ in the repository): the output folder. Each demo starts from a
  clean database of its own: at start it deletes what an earlier demo wrote there (the
  database, artifacts/, work/, run-*.rrd, run-*.png and the logs), nothing else. A folder
  other than demo-out/ must be new, empty or an earlier demo's (it holds a marker file).

Progress: a live display on a terminal; plain lines otherwise (a job's state change at once,
its progress at most every PLAIN_EVERY seconds). The service's and the worker's own output
goes to service.log and worker.log in the output folder.

Ctrl-C (or SIGTERM): the demo cancels its jobs through the API, stops the worker and the
service (SIGTERM, then waits), prints one line and exits with 128 + the signal (130 for
Ctrl-C). A second Ctrl-C while it does so kills them at once."""

from __future__ import annotations

import ctypes
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
from rich.console import Console
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from beaconlib import PRESETS, JobState

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "demo-out"
OUT = Path(os.environ.get("DEMO_OUT") or DEFAULT_OUT).resolve()
ITERATIONS = int(os.environ.get("DEMO_ITERATIONS", "6000"))
PRESET = os.environ.get("DEMO_PRESET") or None
KNN_STEP = float(os.environ["DEMO_KNN_STEP"]) if os.environ.get("DEMO_KNN_STEP") else None
# spec file -> its label in the progress lines and the table (placement / inference)
SPECS = {"learned_map1.json": "learned / learned",
         "human_learned_map1.json": "nbp:beacon9 / learned",
         "human_knn_map1.json": "nbp:beacon9 / kNN"}
POLL_SECONDS = 2.0
PLAIN_EVERY = 5.0  # without a terminal, a job's progress line at most this often
SUBMIT_TOKEN, WORKER_TOKEN = "demo-submit", "demo-worker"
# what a demo writes in its output folder, and so what the next one deletes there
MARKER = ".beacon-lab-demo"
DB_NAME = "beacon-lab.db"
OWN_FILES = (DB_NAME, f"{DB_NAME}-wal", f"{DB_NAME}-shm", f"{DB_NAME}-journal", "service.log", "worker.log")
OWN_GLOBS = ("run-*.rrd", "run-*.png")
OWN_DIRS = ("artifacts", "work")
console = Console()


class Again(Exception):
    """A second interrupt while the demo cleans up after the first."""


def show(path: Path) -> str:
    """``path`` as the user can type it from here: relative below the working directory."""
    path = Path(path)
    cwd = Path.cwd()
    return shlex.quote(str(path.relative_to(cwd) if path.is_relative_to(cwd) else path))


def rerun_command() -> str:
    """The venv's rerun (not on PATH unless the venv is activated)."""
    rerun = Path(sys.executable).parent / "rerun"
    if rerun.exists():
        return show(rerun)
    return f"{shlex.quote(sys.executable)} -m rerun_cli"


def fresh_output(out: Path) -> None:
    """Delete what an earlier demo wrote in ``out`` (only those names, see OWN_*)."""
    if out.exists() and out != DEFAULT_OUT and not (out / MARKER).exists() and any(out.iterdir()):
        raise SystemExit(f"DEMO_OUT={out} is neither empty nor an earlier demo's output folder; "
                         "give a new or empty folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by examples/demo.py: the next demo deletes its own files here\n")
    for name in OWN_FILES:
        (out / name).unlink(missing_ok=True)
    for pattern in OWN_GLOBS:
        for path in out.glob(pattern):
            path.unlink()
    for name in OWN_DIRS:
        if (out / name).is_symlink():
            (out / name).unlink()
        elif (out / name).exists():
            shutil.rmtree(out / name)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:
    """In the child: SIGTERM when the demo dies, even by SIGKILL (Linux). The service stops; a
    worker with a job drains and gives up on the gone service after its retries (a minute)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def table(runs: list[dict], labels: dict[int, str]) -> Table:
    """The comparison, narrow enough for 80 columns."""
    t = Table(title="Beacon Lab demo: map1, 8 channels, standard propagation")
    t.add_column("run", justify="right")
    t.add_column("method", no_wrap=True)
    t.add_column("state", no_wrap=True)
    t.add_column("beacons", justify="right")
    t.add_column("RMSE", justify="right", no_wrap=True)
    t.add_column("max error", justify="right", no_wrap=True)
    for r in runs:
        t.add_row(str(r["id"]), labels.get(r["id"], r["method"]), r["state"],
                  "-" if r["num_beacons"] is None else str(r["num_beacons"]),
                  "-" if r["rmse"] is None else f"{r['rmse']:.4f}",
                  "-" if r["max_error"] is None else f"{r['max_error']:.4f}")
    return t


class PlainProgress:
    """One line per change: a state change at once, progress at most every ``every`` s a job."""

    def __init__(self, labels: dict[int, str], started: float, every: float = PLAIN_EVERY):
        self.labels, self.started, self.every = labels, started, every
        self.last: dict[int, tuple[str, int, float]] = {}

    def __enter__(self):
        return self

    def __exit__(self, *_):
        return False

    def update(self, runs: list[dict]) -> None:
        now = time.monotonic()
        for r in runs:
            pct = int(100 * r["progress"])
            prev = self.last.get(r["id"])
            if prev is not None and prev[0] == r["state"] and (prev[1] == pct or now - prev[2] < self.every):
                continue
            self.last[r["id"]] = (r["state"], pct, now)
            print(f"[{now - self.started:5.0f} s] run {r['id']} {self.labels[r['id']]:<22} {r['state']:<9} {pct:3d}%",
                  flush=True)


class LiveProgress:
    """A bar a job (on a terminal)."""

    def __init__(self, labels: dict[int, str]):
        self.labels = labels
        self.progress = Progress(TextColumn("run {task.fields[run]}"), TextColumn("{task.description:<22}"),
                                 BarColumn(), TaskProgressColumn(), TextColumn("{task.fields[state]:<9}"),
                                 TimeElapsedColumn(), console=console)
        self.tasks = {i: self.progress.add_task(label, total=100, run=i, state="queued") for i, label in labels.items()}

    def __enter__(self):
        self.progress.start()
        return self

    def __exit__(self, *_):
        self.progress.stop()
        return False

    def update(self, runs: list[dict]) -> None:
        for r in runs:
            self.progress.update(self.tasks[r["id"]], completed=100 * r["progress"], state=r["state"])


class Demo:
    def __init__(self, out: Path):
        self.out = out
        self.url = f"http://127.0.0.1:{free_port()}"
        self.env = dict(os.environ, BEACON_DATABASE_URL=f"sqlite:///{out / DB_NAME}",
                        BEACON_ARTIFACT_DIR=str(out / "artifacts"), BEACON_PORT=self.url.rsplit(":", 1)[1],
                        BEACON_TOKENS=json.dumps({SUBMIT_TOKEN: ["submit"], WORKER_TOKEN: ["worker"]}))
        self.service: subprocess.Popen | None = None
        self.worker: subprocess.Popen | None = None
        self.client = self._client()
        self.labels: dict[int, str] = {}  # run id -> label
        self.healthy = False  # the service answered once: jobs may have been submitted

    def _client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {SUBMIT_TOKEN}"}, timeout=60)

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen:
        # a session of its own: Ctrl-C on the terminal reaches the demo only, which then
        # cancels the jobs through the service before it stops the worker and the service
        with open(self.out / log, "ab") as f:
            return subprocess.Popen([sys.executable, "-m", *args], env=self.env, stdin=subprocess.DEVNULL,
                                    stdout=f, stderr=subprocess.STDOUT, start_new_session=True,
                                    preexec_fn=_die_with_parent if sys.platform == "linux" else None)

    def start_service(self) -> bool:
        self.service = self._spawn(["service", "serve"], "service.log")
        deadline = time.time() + 120
        while True:
            try:
                if httpx.get(self.url + "/healthz", timeout=2).status_code == 200:
                    self.healthy = True
                    return True
            except httpx.HTTPError:
                pass
            if time.time() > deadline or self.service.poll() is not None:
                return False
            time.sleep(0.3)

    def start_worker(self) -> None:
        self.worker = self._spawn(["worker", "serve", "--api", self.url, "--token", WORKER_TOKEN, "--heartbeat", "2",
                                   "--work-dir", str(self.out / "work")], "worker.log")

    def submit(self) -> None:
        for name, label in SPECS.items():
            spec = json.loads((ROOT / "examples" / name).read_text())
            if PRESET:
                spec["preset"] = PRESET
            inference = spec.get("inference", {}).get("kind", "learned")
            if inference == "learned":
                spec.setdefault("training", {})["iterations"] = ITERATIONS
            if inference == "knn" and KNN_STEP:
                spec["inference"].setdefault("knn", {})["fingerprint_step"] = KNN_STEP
            res = self.client.post("/api/v1/experiments", json={"spec": spec})
            res.raise_for_status()
            self.labels[res.json()["runs"][0]["id"]] = label

    def runs(self) -> list[dict]:
        out = []
        for i in self.labels:
            res = self.client.get(f"/api/v1/runs/{i}")
            res.raise_for_status()
            out.append(res.json())
        return out

    def follow(self, started: float) -> list[dict]:
        display = LiveProgress(self.labels) if sys.stdout.isatty() else PlainProgress(self.labels, started)
        with display:
            while True:
                runs = self.runs()
                display.update(runs)
                if all(JobState(r["state"]).final for r in runs):
                    return runs
                time.sleep(POLL_SECONDS)

    def fetch(self, run: dict) -> Path:
        """The run's recording and error map, saved in the output folder."""
        dest = self.out / f"run-{run['id']}-{run['method'].replace('/', '_').replace(':', '-')}.rrd"
        rec = self.client.get(f"/api/v1/runs/{run['id']}/artifacts/recording.rrd")
        rec.raise_for_status()
        dest.write_bytes(rec.content)
        png = self.client.get(f"/api/v1/runs/{run['id']}/error-map?format=png")
        if png.status_code == 200:
            dest.with_suffix(".png").write_bytes(png.content)
        return dest

    def cancel_pending(self) -> int:
        """Cancel every job of this service's that is not over yet; returns how many. The
        service is the demo's own (its port, its fresh database, its tokens), so every run
        listed is the demo's, including one whose submission was interrupted before its
        answer came."""
        res = self.client.get("/api/v1/runs", params={"limit": 500})
        res.raise_for_status()
        pending = [r for r in res.json()["items"] if not JobState(r["state"]).final]
        for experiment in sorted({r["experiment_id"] for r in pending}):
            self.client.post(f"/api/v1/experiments/{experiment}/cancel").raise_for_status()
        return len(pending)

    def unfinished(self) -> int:
        """Jobs still queued or running (after the worker stopped: none, unless it was killed)."""
        res = self.client.get("/api/v1/runs", params={"limit": 500})
        res.raise_for_status()
        return sum(r["state"] in (JobState.QUEUED, JobState.RUNNING) for r in res.json()["items"])

    @staticmethod
    def _stop(proc: subprocess.Popen | None, wait: float) -> None:
        if proc is None or proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def stop_worker(self) -> None:
        # the worker drains on SIGTERM: a job cancelled above ends as cancelled, not queued
        self._stop(self.worker, 60)

    def stop_service(self) -> None:
        self._stop(self.service, 30)

    def kill(self) -> None:
        for proc in (self.worker, self.service):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()


def interrupt(signum, _frame):
    raise KeyboardInterrupt(signum)


def again(_signum, _frame):
    raise Again


def report(demo: Demo, runs: list[dict]) -> None:
    """The table, then a command a recording (while the service still runs: it serves them)."""
    console.print()
    console.print(table(runs, demo.labels))
    rerun = rerun_command()
    saved = []
    for r in runs:
        if r["state"] != JobState.SUCCEEDED:
            console.print(f"[red]run {r['id']} {r['state']}: {r['error']}[/]", soft_wrap=True)
        else:
            saved.append((r, demo.fetch(r)))
    if saved:
        console.print("\nrecordings (the Rerun viewer of this venv; error maps beside them as .png):")
    for r, dest in saved:
        png = dest.with_suffix(".png")
        console.print(f"  run {r['id']} {demo.labels[r['id']]}", highlight=False, markup=False)
        # soft_wrap: a long path stays on one line, to be copied whole
        console.print(f"    {rerun} {show(dest)}", soft_wrap=True, highlight=False, markup=False)
        if png.exists():
            console.print(f"    error map: {show(png)}", soft_wrap=True, highlight=False, markup=False)


def run(demo: Demo, started: float) -> int:
    out = demo.out
    console.print(f"[bold]starting the service[/] on {demo.url}")
    console.print(f"  database {show(out / DB_NAME)}; logs {show(out / 'service.log')}, {show(out / 'worker.log')}",
                  soft_wrap=True, highlight=False)
    if not demo.start_service():
        console.print(f"[red]the service did not start[/]; see {show(out / 'service.log')}", soft_wrap=True)
        return 1
    console.print("[bold]starting one worker[/]")
    demo.start_worker()
    demo.submit()
    console.print(f"submitted {len(demo.labels)} jobs (runs {', '.join(map(str, demo.labels))}); "
                  f"training shortened to {ITERATIONS} iterations")
    runs = demo.follow(started)
    report(demo, runs)
    return 0 if all(r["state"] == JobState.SUCCEEDED for r in runs) else 1


def shutdown(demo: Demo) -> tuple[int | None, int]:
    """Cancel what is not over, stop the worker (it drains), then the service: (jobs
    cancelled or None when that failed, jobs still queued or running at the end)."""
    alive = demo.healthy and demo.service is not None and demo.service.poll() is None
    demo.client.close()  # an interrupt may have cut a request short: a new client for the rest
    demo.client = demo._client()
    cancelled: int | None = 0
    if alive:
        try:
            cancelled = demo.cancel_pending()
        except httpx.HTTPError as exc:
            cancelled = None
            console.print(f"[red]could not cancel the jobs: {exc}[/]", soft_wrap=True)
    demo.stop_worker()
    left = 0
    if alive:
        try:
            left = demo.unfinished()
        except httpx.HTTPError:
            pass
    demo.stop_service()
    return cancelled, left


def main() -> int:
    # set, not inherited: a shell starts a background command with SIGINT ignored
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    started = time.monotonic()
    fresh_output(OUT)
    demo = Demo(OUT)
    code, signum = 1, None
    try:
        code = run(demo, started)
    except KeyboardInterrupt as exc:
        signum = exc.args[0] if exc.args else signal.SIGINT
    except httpx.HTTPError as exc:
        console.print(f"[red]error talking to the service: {exc}[/]; see {show(OUT / 'service.log')}",
                      soft_wrap=True)
    except BaseException:  # a bug: stop what was started, then show it
        demo.kill()
        raise
    signal.signal(signal.SIGINT, again)
    signal.signal(signal.SIGTERM, again)
    try:
        cancelled, left = shutdown(demo)
    except Again:
        demo.kill()
        print(f"interrupted twice: killed the worker and the service; {show(OUT)} may hold unfinished jobs "
              "(the next demo starts from a clean database)", flush=True)
        return 128 + (signum or signal.SIGINT)
    finally:
        demo.client.close()
    if left:
        console.print(f"[red]{left} jobs were still queued or running when the service stopped "
                      f"(see {show(OUT / 'worker.log')})[/]", soft_wrap=True)
    if signum is not None:
        print(f"interrupted: cancelled {'?' if cancelled is None else cancelled} jobs", flush=True)
        return 128 + signum
    console.print(f"\nthe service and the worker have stopped; demo wall time {time.monotonic() - started:.0f} s")
    console.print(f"logs: {show(OUT / 'service.log')}, {show(OUT / 'worker.log')}", soft_wrap=True, highlight=False)
    full = PRESETS["quick"]["training"]["iterations"]
    if code == 0 and ITERATIONS < full:
        # say so, or a first-time user reads the short run as the method's result
        console.print(f"[dim]{ITERATIONS} iterations is a shortened run: the learned placement is still "
                      f"selecting (hundreds of beacons); at the quick preset's {full:,} it keeps ~50 and "
                      "beats nbp:beacon9 (make reproduce; docs/reproduction.md).[/]")
    return code


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # before the demo had started anything
        sys.exit(130)
