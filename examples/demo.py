"""`make demo`: start the service on SQLite and one worker, submit a comparison the learned
placement honestly wins in a couple of minutes, follow it stage by stage, print the table,
draw the error maps on one colour scale, stop what it started.

The comparison (examples/demo/*.json): 8 beacons on map 1's walls with 2 channels, a
learned localizer trained 3,000 iterations (the smoke preset's network) for each of
three placements: learned (``placement.budget: 8``), a grid of 8 and a perimeter of 8. With
fewer channels than beacons, where each beacon goes and which channel it shares decide what
a receiver can tell apart, and that is what the learned placement learns. The map's
candidate sites are a 10 x 7 grid (``examples/data/map1_demo.json``) rather than the built-in
25 x 25, so the placement has 70 sites to choose from and learns them within the budget.
The set-up was chosen on seeds 101 and 102 (docs/benchmarks.md, "The demo"); the demo runs
seed 0. Runs this short do not compile (``training.compile`` is off in the smoke preset):
compiling costs more on two cores than it saves in 3,000 steps.

Knobs (environment variables):

- DEMO_ITERATIONS (default 3000): training iterations of every run.
- DEMO_PRESET (default: none, the specs' own smoke): a preset for every spec; with a preset
  and no DEMO_ITERATIONS, the preset's own length (quick: 40,000 iterations, an hour or more).
- DEMO_SEED (default 0): the seed of every run (the set-up was tuned on 101 and 102).
- DEMO_OUT (default demo-out/ in the repository): the output folder. Each demo starts from a
  clean database of its own: at start it deletes what an earlier demo wrote there (the
  database, artifacts/, work/, run-*.rrd, run-*.png and the logs), nothing else. A folder
  other than demo-out/ must be new, empty or an earlier demo's (it holds a marker file).

Progress: each stage as it starts (the service, the worker, then per run: waiting, building
or compiling, training k/N at it/s with an ETA, evaluating); a live display on a terminal,
plain lines otherwise (a stage change at once, training at most every PLAIN_EVERY seconds).
The service's and the worker's own output goes to service.log and worker.log in the output
folder.

Ctrl-C (or SIGTERM): the demo cancels its jobs through the API, stops the worker and the
service (SIGTERM, then waits), prints one line and exits with 128 + the signal (130 for
Ctrl-C). A second Ctrl-C while it does so kills them at once."""

from __future__ import annotations

import ctypes
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from beaconlib import PRESETS, JobState, load_map, parse_spec
from worker.console import viewer_command

ROOT = Path(__file__).resolve().parent.parent
SPEC_DIR = ROOT / "examples" / "demo"
DEFAULT_OUT = ROOT / "demo-out"
OUT = Path(os.environ.get("DEMO_OUT") or DEFAULT_OUT).resolve()
PRESET = os.environ.get("DEMO_PRESET") or None
ITERATIONS = int(os.environ["DEMO_ITERATIONS"]) if os.environ.get("DEMO_ITERATIONS") else None
SEED = int(os.environ.get("DEMO_SEED") or 0)
TUNED_ON = (101, 102)  # the seeds the set-up was chosen on (docs/benchmarks.md)
# spec file -> its label in the progress lines and the table (the placement; all learn a localizer)
SPECS = {"learned.json": "learned (k=8)", "grid.json": "grid(8)", "perimeter.json": "perimeter(8)"}
LEARNED = "learned (k=8)"
POLL_SECONDS = 1.0
PLAIN_EVERY = 5.0  # without a terminal, a job's training line at most this often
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


def here(path: Path) -> str:
    """``path`` relative below the working directory, else absolute."""
    path = Path(path)
    cwd = Path.cwd()
    return str(path.relative_to(cwd) if path.is_relative_to(cwd) else path)


def show(path: Path) -> str:
    """``path`` as the user can type it from here (quoted for the shell where it must be)."""
    return shlex.quote(here(path))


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


def spec_of(name: str) -> dict:
    """A demo spec with the knobs applied (its map still the file it names)."""
    spec = json.loads((SPEC_DIR / name).read_text())
    spec["seed"] = SEED
    if PRESET:
        spec["preset"] = PRESET
        if ITERATIONS is None:
            spec.setdefault("training", {}).pop("iterations", None)
    if ITERATIONS is not None:
        spec.setdefault("training", {})["iterations"] = ITERATIONS
    return spec


def best_of(runs: list[dict]) -> dict | None:
    done = [r for r in runs if r["state"] == JobState.SUCCEEDED and r["rmse"] is not None]
    return min(done, key=lambda r: r["rmse"]) if done else None


def table(runs: list[dict], labels: dict[int, str], setup: str, chance: dict[int, float] | None = None) -> Table:
    """The comparison, narrow enough for 80 columns: errors in map units, the best marked,
    each RMSE against chance (always answering the centre of the map), "near chance" above
    half of it."""
    best = best_of(runs)
    chance = chance or {}
    known = [c for c in chance.values() if c]
    told = f" Chance (always answering the centre): {known[0]:.4f}." if known else ""
    t = Table(title="Beacon Lab demo: where should 8 beacons go?", caption=f"{setup}. Errors in map units (map 1 "
              f"is 1 wide), lower is better; * the best.{told}", caption_justify="left")
    t.add_column("run", justify="right")
    t.add_column("placement", no_wrap=True)
    t.add_column("state", no_wrap=True)
    t.add_column("beacons", justify="right")
    t.add_column("RMSE", justify="right", no_wrap=True)
    t.add_column("max error", justify="right", no_wrap=True)
    t.add_column("of chance", justify="right", no_wrap=True)
    for r in runs:
        mark = " *" if best is not None and r["id"] == best["id"] else "  "
        c = chance.get(r["id"])
        share = (
            "-" if r["rmse"] is None or not c else (f"{r['rmse'] / c:.0%}" + (" near" if r["rmse"] > 0.5 * c else ""))
        )
        t.add_row(str(r["id"]), labels.get(r["id"], r["method"]), r["state"],
                  "-" if r["num_beacons"] is None else str(r["num_beacons"]),
                  ("-" if r["rmse"] is None else f"{r['rmse']:.4f}") + mark,
                  "-" if r["max_error"] is None else f"{r['max_error']:.4f}", share)
    return t


class Stages:
    """What a run is doing, from what the service says of it: its state, its progress (the
    fraction of its iterations) and, while it trains, the rate seen since training began."""

    def __init__(self, iterations: dict[int, int], compiles: dict[int, bool]):
        self.iterations, self.compiles = iterations, compiles
        self.first: dict[int, tuple[float, float]] = {}  # run -> (time, iteration) of the first step seen

    def describe(self, r: dict, now: float) -> tuple[str, str]:
        """(stage, detail): the stage a line is printed for at once, and the changing detail."""
        state, total = r["state"], self.iterations[r["id"]]
        if state == JobState.QUEUED:
            return "waiting for the worker", ""
        if state == JobState.SUCCEEDED:
            return "done", ""
        if state != JobState.RUNNING:
            return state, ""
        done = r["progress"] * total
        if done <= 0:
            return ("compiling" if self.compiles[r["id"]] else "building the model"), ""
        if done >= total:
            return "evaluating the error map", ""
        start = self.first.setdefault(r["id"], (now, done))
        rate = (done - start[1]) / (now - start[0]) if now > start[0] and done > start[1] else None
        detail = f"{done:,.0f}/{total:,}"
        if rate:
            detail += f", {rate:,.0f} it/s, ETA {(total - done) / rate:,.0f} s"
        return "training", detail


class PlainProgress:
    """One line per change: a stage at once, training at most every ``every`` s a run."""

    def __init__(self, labels: dict[int, str], stages: Stages, started: float, every: float = PLAIN_EVERY):
        self.labels, self.stages, self.started, self.every = labels, stages, started, every
        self.last: dict[int, tuple[str, float]] = {}

    def __enter__(self):
        return self

    def __exit__(self, *_):
        return False

    def update(self, runs: list[dict]) -> None:
        now = time.monotonic()
        for r in runs:
            stage, detail = self.stages.describe(r, now)
            prev = self.last.get(r["id"])
            if prev is not None and prev[0] == stage and (not detail or now - prev[1] < self.every):
                continue
            self.last[r["id"]] = (stage, now)
            text = f"{stage} {detail}".rstrip()
            print(f"[{now - self.started:5.0f} s] run {r['id']} {self.labels[r['id']]:<14} {r['state']:<9} {text}",
                  flush=True)


class LiveProgress:
    """A bar a run, with its stage (on a terminal)."""

    def __init__(self, labels: dict[int, str], stages: Stages):
        self.labels, self.stages = labels, stages
        self.progress = Progress(TextColumn("run {task.fields[run]}"), TextColumn("{task.description:<14}"),
                                 BarColumn(bar_width=20), TaskProgressColumn(), TextColumn("{task.fields[stage]}"),
                                 TimeElapsedColumn(), console=console)
        self.tasks = {i: self.progress.add_task(label, total=100, run=i, stage="waiting")
                      for i, label in labels.items()}

    def __enter__(self):
        self.progress.start()
        return self

    def __exit__(self, *_):
        self.progress.stop()
        return False

    def update(self, runs: list[dict]) -> None:
        now = time.monotonic()
        for r in runs:
            stage, detail = self.stages.describe(r, now)
            self.progress.update(self.tasks[r["id"]], completed=100 * r["progress"], stage=f"{stage} {detail}".rstrip())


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
        self.iterations: dict[int, int] = {}  # run id -> its training iterations
        self.compiles: dict[int, bool] = {}  # run id -> whether its training compiles
        self.setup = ""  # the comparison's set-up, for the table's title
        self.healthy = False  # the service answered once: jobs may have been submitted
        self.closing = ""  # what the comparison showed, said last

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
        # the three runs at once, one thread each: each shows its own rate and ETA
        self.worker = self._spawn(["worker", "serve", "--api", self.url, "--token", WORKER_TOKEN, "--heartbeat", "1",
                                   "--concurrency", str(len(SPECS)), "--work-dir", str(self.out / "work")],
                                  "worker.log")

    def submit(self) -> None:
        """Store the demo's map, then submit each spec naming it."""
        specs = {name: spec_of(name) for name in SPECS}
        map_file = (SPEC_DIR / next(iter(specs.values()))["map"]).resolve()
        plan = load_map(map_file)
        res = self.client.post("/api/v1/maps", json={**plan.to_dict(), "name": plan.name})
        res.raise_for_status()
        for name, label in SPECS.items():
            spec = {**specs[name], "map": plan.name}
            parsed = parse_spec(spec)
            res = self.client.post("/api/v1/experiments", json={"spec": spec})
            res.raise_for_status()
            run_id = res.json()["runs"][0]["id"]
            self.labels[run_id] = label
            self.iterations[run_id] = parsed.training.iterations
            self.compiles[run_id] = parsed.training.compile
        nx, ny = plan.site_grid or (plan.num_sites, 1)
        self.setup = (f"Map 1 with {nx} x {ny} candidate sites, 8 beacons on {parsed.channels} channels, each "
                      f"placement with a learned localizer: {parsed.training.preset} preset, "
                      f"{parsed.training.iterations:,} iterations, seed {parsed.seed} (set-up tuned on seeds "
                      f"{', '.join(map(str, TUNED_ON))}); evaluation {parsed.evaluation_protocol}")

    def runs(self) -> list[dict]:
        out = []
        for i in self.labels:
            res = self.client.get(f"/api/v1/runs/{i}")
            res.raise_for_status()
            out.append(res.json())
        return out

    def follow(self, started: float) -> list[dict]:
        stages = Stages(self.iterations, self.compiles)
        display = (
            LiveProgress(self.labels, stages) if sys.stdout.isatty() else PlainProgress(self.labels, stages, started)
        )
        with display:
            while True:
                runs = self.runs()
                display.update(runs)
                if all(JobState(r["state"]).final for r in runs):
                    return runs
                time.sleep(POLL_SECONDS)

    def fetch(self, run: dict, scale_max: float) -> Path:
        """The run's recording and error map (on the comparison's colour scale, titled), saved
        in the output folder."""
        dest = self.out / f"run-{run['id']}-{re.sub(r'[^A-Za-z0-9.]+', '-', run['method']).strip('-')}.rrd"
        rec = self.client.get(f"/api/v1/runs/{run['id']}/artifacts/recording.rrd")
        rec.raise_for_status()
        dest.write_bytes(rec.content)
        title = f"run {run['id']}, {self.labels[run['id']]}, RMSE {run['rmse']:.4f} map units"
        png = self.client.get(f"/api/v1/runs/{run['id']}/error-map",
                              params={"format": "png", "scale_max": f"{scale_max:.6g}", "title": title})
        if png.status_code == 200:
            dest.with_suffix(".png").write_bytes(png.content)
        return dest

    def scale_max(self, runs: list[dict]) -> float:
        """One colour scale for the comparison: the largest of the runs' own tops (each error
        map's 99th percentile, as a picture of one run would use)."""
        tops = []
        for r in runs:
            res = self.client.get(f"/api/v1/runs/{r['id']}/error-map")
            res.raise_for_status()
            values = np.array(res.json()["values"], dtype=float)
            tops.append(float(np.quantile(values[np.isfinite(values)], 0.99)))
        return max(tops)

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
    """The table, then the pictures and a command a recording (while the service still runs:
    it serves them)."""
    console.print()
    chance = {}
    for r in runs:  # each run's chance reference (its metrics: always answering the centre)
        if r["state"] == JobState.SUCCEEDED:
            metrics = demo.client.get(f"/api/v1/runs/{r['id']}").json().get("metrics") or {}
            chance[r["id"]] = metrics.get("chance_rmse")
    console.print(table(runs, demo.labels, demo.setup, chance))
    saved = []
    for r in runs:
        if r["state"] != JobState.SUCCEEDED:
            console.print(f"[red]run {r['id']} {r['state']}: {r['error']}[/]", soft_wrap=True)
    done = [r for r in runs if r["state"] == JobState.SUCCEEDED]
    if done:
        top = demo.scale_max(done)
        saved = [(r, demo.fetch(r, top)) for r in done]
        console.print(f"\nerror maps (one colour scale for all: 0 to {top:.3g} map units), and recordings "
                      "(the Rerun viewer of this venv):", highlight=False)
    for r, dest in saved:
        png = dest.with_suffix(".png")
        console.print(f"  run {r['id']} {demo.labels[r['id']]}", highlight=False, markup=False)
        if png.exists():
            console.print(f"    picture:   {show(png)}", soft_wrap=True, highlight=False, markup=False)
        # soft_wrap: a long path stays on one line, to be copied whole
        console.print(f"    recording: {viewer_command(here(dest))}", soft_wrap=True, highlight=False, markup=False)
    if saved and "--web-viewer" in viewer_command("x"):
        console.print("  (no display here: the viewer serves http://127.0.0.1:9090 on this machine)", highlight=False)


def verdict(demo: Demo, runs: list[dict]) -> str:
    """The closing line: what this run of the demo showed, with the numbers it got."""
    by_label = {demo.labels[r["id"]]: r for r in runs if r["state"] == JobState.SUCCEEDED and r["rmse"] is not None}
    learned = by_label.get(LEARNED)
    fixed = [r for label, r in by_label.items() if label != LEARNED]
    if learned is None or not fixed:
        return "not every run finished, so there is no comparison this time"
    rival = min(fixed, key=lambda r: r["rmse"])
    gain = 100 * (1 - learned["rmse"] / rival["rmse"])
    name = demo.labels[rival["id"]]
    if gain > 0:
        return (f"the learned placement wins here: RMSE {learned['rmse']:.4f} against {rival['rmse']:.4f} for the best "
                f"fixed layout, {name} ({gain:.0f} % lower), with the same beacons, localizer and training")
    return (f"the learned placement does not win here: RMSE {learned['rmse']:.4f} against {rival['rmse']:.4f} for "
            f"{name}; on the seeds the set-up was tuned on ({', '.join(map(str, TUNED_ON))}) it did")


def run(demo: Demo, started: float) -> int:
    out = demo.out
    console.print(f"[bold]starting the service[/] on {demo.url}")
    console.print(f"  database {show(out / DB_NAME)}; logs {show(out / 'service.log')}, {show(out / 'worker.log')}",
                  soft_wrap=True, highlight=False)
    if not demo.start_service():
        console.print(f"[red]the service did not start[/]; see {show(out / 'service.log')}", soft_wrap=True)
        return 1
    console.print("[bold]starting one worker[/] (it loads torch first: seconds)")
    demo.start_worker()
    demo.submit()
    console.print(f"[bold]submitted {len(demo.labels)} runs[/] (runs {', '.join(map(str, demo.labels))}): "
                  f"{demo.setup}", soft_wrap=True, highlight=False)
    runs = demo.follow(started)
    report(demo, runs)
    demo.closing = verdict(demo, runs)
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
    if code == 0 and demo.closing:
        full = PRESETS["quick"]["training"]["iterations"]
        console.print(f"{demo.closing}.", highlight=False, soft_wrap=True)
        # say so, or a first-time user reads the short run as the paper's result
        console.print(f"[dim]The paper's comparison (hundreds of sites, 8 channels, {full:,} iterations of the quick "
                      "preset, against its hand-crafted layouts): make reproduce, docs/reproduction.md.[/]",
                      soft_wrap=True)
    return code


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # before the demo had started anything
        sys.exit(130)
