"""``beacon-worker``: run specs locally, serve the service's queue, or submit and follow."""

from __future__ import annotations

# first, before anything imports torch: a fixed thread pool, no dynamic threading
import worker.threads  # noqa: F401

# isort: split

import json
import logging
import sys
import threading
import time
from pathlib import Path

import torch
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from beaconlib import BeaconLabError, Cancelled, JobState
from worker.client import AuthRefused, ServiceClient, ServiceError
from worker.runner import CheckpointError, RunHooks, run_spec
from worker.serve import QueueWorker
from worker.specfile import SpecFileError, load_spec, read_spec_data
from worker.threads import THREADS_ENV, default_threads, pin_environment

cli = typer.Typer(add_completion=False, help="Beacon Lab worker: local runs, queue serving, submissions.")
console = Console(stderr=True)
out = Console()

SUMMARY_METRICS = ("rmse", "max_error", "mean_error", "median_error", "p90_error", "num_beacons", "best_k")


def fail(message: str, code: int = 2):
    console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


def metrics_table(title: str, rows: list[dict]) -> Table:
    table = Table(title=title)
    keys = [k for k in ("run", "method", "state", *SUMMARY_METRICS) if any(k in r for r in rows)]
    for k in keys:
        table.add_column(k, justify="right" if k not in ("run", "method", "state") else "left")
    for r in rows:
        table.add_row(*[_fmt(r.get(k)) for k in keys])
    return table


def use_threads(threads: int) -> int:
    """Fix torch's CPU thread pool at ``threads`` (and what child processes inherit)."""
    pin_environment(threads)
    torch.set_num_threads(threads)
    return threads


THREADS_HELP = f"CPU threads per job (default: ${THREADS_ENV}, else the CPUs available, shared out by --concurrency)"


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4f}"
    return str(v)


@cli.command()
def run(
    spec: Path = typer.Argument(..., help="spec file (JSON or YAML)"),
    out_dir: Path = typer.Option(Path("runs/latest"), "--out", help="where result.json, recording.rrd go"),
    device: str = typer.Option(None, help="cpu or cuda (default: the spec's training.device)"),
    resume: Path = typer.Option(None, help="checkpoint.pt to resume from"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar or table"),
    threads: int = typer.Option(None, min=1, envvar=THREADS_ENV, help=THREADS_HELP),
):
    """Run a spec locally, no service needed."""
    use_threads(threads or default_threads())
    if device not in (None, "cpu", "cuda", "auto"):
        fail(f"--device must be cpu or cuda, got {device!r}")
    try:
        parsed = load_spec(spec)
    except SpecFileError as exc:
        fail(str(exc))
    if resume is not None and not resume.is_file():
        fail(f"--resume: no checkpoint at {resume}")
    total = parsed.training.iterations if parsed.kind == "localization" and parsed.inference.kind == "learned" else 0
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                        TextColumn("loss {task.fields[loss]}"), TextColumn("beacons {task.fields[beacons]}"),
                        TimeElapsedColumn(), TimeRemainingColumn(), console=console, disable=quiet or total == 0)
    task = progress.add_task(parsed.name, total=total or 1, loss="-", beacons="-")

    def on_progress(iteration, _total, metrics):
        progress.update(task, completed=iteration, loss=f"{metrics.get('mse', float('nan')):.4f}",
                        beacons=f"{metrics.get('beacons', 0):.0f}")

    try:
        with progress:
            outcome = run_spec(parsed, out_dir, device=device, resume=resume, hooks=RunHooks(progress=on_progress))
    except (BeaconLabError, CheckpointError) as exc:
        fail(str(exc))
    except Cancelled:
        fail("run cancelled", 1)
    except ValueError as exc:
        fail(str(exc))
    if not quiet:
        m = outcome.result["metrics"]
        out.print(metrics_table(parsed.name, [{"run": parsed.name, **m}]))
        out.print(f"result:    {outcome.result_path}\nrecording: {outcome.recording_path}  "
                  f"(open with: rerun {outcome.recording_path})")


@cli.command()
def serve(
    api: str = typer.Option(..., envvar="BEACON_API", help="service URL, e.g. http://127.0.0.1:8000"),
    token: str = typer.Option(None, envvar="BEACON_TOKEN", help="a token with the worker scope"),
    concurrency: int = typer.Option(1, min=1, max=64, help="jobs run in parallel"),
    once: bool = typer.Option(False, help="process one job (or none) and exit"),
    device: str = typer.Option(None, help="cpu or cuda"),
    worker_id: str = typer.Option(None, help="default: host-pid-random"),
    work_dir: Path = typer.Option(None, help="scratch directory for job outputs"),
    heartbeat: float = typer.Option(5.0, help="seconds between heartbeats"),
    grace: float = typer.Option(10.0, help="on SIGTERM, finish a job that ends within this many seconds"),
    threads: int = typer.Option(None, min=1, envvar=THREADS_ENV, help=THREADS_HELP),
    verbose: bool = typer.Option(False, "--verbose", "-v"),
):
    """Claim jobs from the service and run them until stopped (SIGTERM drains)."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(asctime)s %(message)s")
    use_threads(threads or max(1, default_threads() // concurrency))
    client = ServiceClient(api, token)
    workers = [QueueWorker(client, worker_id=f"{worker_id}-{i}" if worker_id and concurrency > 1 else worker_id,
                           device=device, work_dir=work_dir, heartbeat_seconds=heartbeat, grace_seconds=grace)
               for i in range(concurrency)]
    primary = workers[0]
    primary.install_signal_handlers()
    for w in workers[1:]:
        w.draining = primary.draining
    errors: list[Exception] = []

    def loop(w):
        try:
            w.serve(once=once)
        except Exception as exc:
            errors.append(exc)
            primary.draining.set()

    loops = [threading.Thread(target=loop, args=(w,)) for w in workers]
    for t in loops:
        t.start()
    for t in loops:
        while t.is_alive():
            t.join(0.5)
    client.close()
    if errors:
        exc = errors[0]
        fail(str(exc), 3 if isinstance(exc, AuthRefused) else 1)


@cli.command()
def submit(
    spec: Path = typer.Argument(..., help="spec file (JSON or YAML)"),
    api: str = typer.Option(..., envvar="BEACON_API"),
    token: str = typer.Option(None, envvar="BEACON_TOKEN", help="a token with the submit scope"),
    sweep: list[str] = typer.Option(None, help="PATH=V1,V2 (JSON values), repeatable"),
    priority: int = typer.Option(0),
    wait: bool = typer.Option(False, help="follow progress to the end and print the run table"),
    poll: float = typer.Option(2.0),
    retry_seconds: float = typer.Option(30.0, help="keep retrying an unreachable service this long"),
):
    """Submit a spec to the service (a convenience client over REST)."""
    try:
        data = read_spec_data(spec)
    except SpecFileError as exc:
        fail(str(exc))
    sweeps = {}
    for item in sweep or []:
        if "=" not in item:
            fail(f"--sweep {item!r}: expected PATH=V1,V2")
        key, values = item.split("=", 1)
        sweeps[key] = [_parse_value(v) for v in values.split(",")]
    client = ServiceClient(api, token, retry_seconds=retry_seconds)
    try:
        res = client.send("POST", "/api/v1/experiments", json={"spec": data, "sweep": sweeps or None,
                                                                "priority": priority})
        if res.status_code == 422:
            details = res.json()["detail"]
            lines = [f"{'.'.join(str(p) for p in d['loc'][1:])}: {d['msg']}" for d in details] if isinstance(details, list) else [str(details)]
            fail("invalid spec\n" + "\n".join(lines))
        if res.status_code in (401, 403):
            fail(f"the service refused the token ({res.status_code})", 3)
        if res.status_code >= 400:
            fail(f"submission refused ({res.status_code}): {res.text[:500]}")
        experiment = res.json()
        out.print(f"experiment {experiment['id']}: {len(experiment['runs'])} run(s) queued")
        if wait:
            experiment = follow(client, experiment["id"], poll)
        out.print(metrics_table(f"experiment {experiment['id']}", [_run_row(r) for r in experiment["runs"]]))
        if wait and any(r["state"] != JobState.SUCCEEDED for r in experiment["runs"]):
            raise typer.Exit(1)
    except AuthRefused as exc:
        fail(str(exc), 3)
    except (ServiceError, OSError) as exc:
        fail(str(exc), 1)
    finally:
        client.close()


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _run_row(r: dict) -> dict:
    return {"run": r["id"], "method": r["method"], "state": r["state"], "rmse": r.get("rmse"),
            "max_error": r.get("max_error"), "num_beacons": r.get("num_beacons")}


def follow(client: ServiceClient, experiment_id: int, poll: float) -> dict:
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=console) as progress:
        task = progress.add_task(f"experiment {experiment_id}", total=1.0)
        while True:
            exp = client.request("GET", f"/api/v1/experiments/{experiment_id}").json()
            runs = exp["runs"]
            done = sum(1.0 if JobState(r["state"]).final else r["progress"] for r in runs)
            progress.update(task, completed=done / max(len(runs), 1))
            if all(JobState(r["state"]).final for r in runs):
                return exp
            time.sleep(poll)


def main() -> None:
    try:
        cli()
    except KeyboardInterrupt:
        sys.exit(130)
