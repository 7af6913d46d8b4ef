"""``beacon-worker``: run specs locally, serve the service's queue, or submit and follow."""

from __future__ import annotations

# first, before anything imports torch: a fixed thread pool, no dynamic threading
import worker.threads  # noqa: F401

# isort: split

import sys
import threading
from pathlib import Path

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from beaconlib import BeaconLabError, Cancelled, Outcome, protocol
from worker import jobs, logs, remote
from worker.client import AuthRefused, ServiceClient
from worker.console import (
    Ticker,
    err,
    fail,
    metrics_table,
    out,
    result_table,
    show_table,
    viewer_command,
)
from worker.devices import DeviceError, plan_serving
from worker.local import default_api
from worker.specfile import SpecFileError, read_spec_file, validate, with_overrides
from worker.sweep import failure_line, run_sweep, sweep_specs
from worker.threads import CHOSEN, THREADS_ENV, busy_note, default_threads, pin_environment

# The client commands (``--help``, ``submit``, ``maps``, ``runs``) answer in well under a
# second: torch, rerun and scikit-learn (seconds to import) load only inside ``run`` and
# ``serve``, which need them (tests/worker/test_cli_imports.py holds it).

cli = typer.Typer(add_completion=False, help="Beacon Lab worker: local runs, queue serving, submissions.")
cli.command()(remote.submit)
cli.add_typer(remote.maps, name="maps")
cli.add_typer(remote.runs, name="runs")
for command in (jobs.cancel, jobs.retry, jobs.show, jobs.download, jobs.leaderboard):
    cli.command()(command)
cli.add_typer(jobs.datasets, name="datasets")


def use_threads(threads: int) -> int:
    """Fix torch's CPU thread pool at ``threads`` (and what child processes inherit)."""
    pin_environment(threads)
    import torch

    torch.set_num_threads(threads)
    return threads


THREADS_HELP = (f"CPU threads per job (default: ${THREADS_ENV}, else the caller's $OMP_NUM_THREADS or "
                "$MKL_NUM_THREADS, else the CPUs available, shared out by --concurrency)")


@cli.command()
def run(
    spec: Path = typer.Argument(..., help="spec file (JSON or YAML)"),
    preset: str = typer.Option(None, help="smoke, quick or paper: the spec's top-level preset"),
    set_: list[str] = typer.Option(None, "--set", help="PATH=VALUE, e.g. training.iterations=2000 (repeatable)"),
    out_dir: Path = typer.Option(
        Path("runs/latest"), "--out", help=f"where {protocol.RESULT_FILE}, {protocol.RECORDING_FILE} go"
    ),
    device: str = typer.Option(None, help="cpu or cuda (default: the spec's training.device)"),
    resume: Path = typer.Option(None, help=f"{protocol.CHECKPOINT_FILE} to resume from"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar or table"),
    threads: int = typer.Option(None, min=1, envvar=THREADS_ENV, help=THREADS_HELP),
    sweep: list[str] = typer.Option(
        None,
        help="PATH=V1,V2 (JSON values), repeatable: one run per combination, "
        "in <out>/point-NNN (a 'sweep' section in the file works too)",
    ),
    group: int = typer.Option(
        None,
        min=1,
        max=64,
        help="a sweep's points that can train as one model run in "
        "groups of up to this many (default: 4 on a CPU, 32 on a GPU; 1: one at a time)",
    ),
):
    """Run a spec (or a sweep of it) locally, no service needed."""
    if device not in (None, "cpu", "cuda", "auto"):
        fail(f"--device must be cpu or cuda, got {device!r}")
    try:  # the spec is checked before torch loads: a typo answers at once
        data, section = read_spec_file(spec)
        data = with_overrides(data, preset, set_ or ())
        sweeps = {**(section or {}), **remote.parse_sweeps(sweep)}
        if sweeps:
            if resume is not None:
                fail("--resume: resumes one run, not a sweep")
            points = sweep_specs(data, sweeps, spec)
        else:
            parsed = validate(data, spec)
    except SpecFileError as exc:
        fail(str(exc))
    use_threads(threads or default_threads())
    note = None if threads or quiet else busy_note(*CHOSEN)
    if note:
        err.print(note, highlight=False, soft_wrap=True)
    from worker.runner import CheckpointError, RunHooks, run_spec
    from worker.serve import default_group_size

    if sweeps:
        run_points(points, out_dir, group or default_group_size(), device, quiet)
        return
    if resume is not None and not resume.is_file():
        fail(f"--resume: no checkpoint at {resume}")
    total = parsed.progress_total
    live = sys.stderr.isatty() and not quiet
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("loss {task.fields[loss]}"),
        TextColumn("beacons {task.fields[beacons]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        disable=not live or total == 0,
    )
    task = progress.add_task(parsed.name, total=total or 1, loss="-", beacons="-")
    ticker = Ticker(5.0)

    def on_progress(iteration, _total, metrics):
        loss, beacons = f"{metrics.get('mse', float('nan')):.4f}", f"{metrics.get('beacons', 0):.0f}"
        progress.update(task, completed=iteration, loss=loss, beacons=beacons)
        if not live and not quiet and total and ticker.due():
            err.print(f"{parsed.name}: iteration {iteration}/{total}, mse {loss}, beacons {beacons}", highlight=False)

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
        show_table(result_table(parsed.name, outcome.result, parsed.method_label))
        out.print(f"result:    {outcome.result_path}\nrecording: {outcome.recording_path}\n"
                  f"open it:   {viewer_command(outcome.recording_path)}", highlight=False, soft_wrap=True)


def run_points(points: list, out_dir: Path, group: int, device: str | None, quiet: bool) -> None:
    """A sweep's points, grouped (``worker.sweep``), with a line per point and a table: a
    failed point is one line of its own (the others' results are kept), and the command
    then exits 1."""
    specs = [spec for _, spec in points]
    ticker = Ticker(5.0)

    def on_progress(point, iteration, total, metrics):
        if not quiet and total and (ticker.due() or iteration == total):
            err.print(f"point {point}: iteration {iteration}/{total}, mse {metrics.get('mse', float('nan')):.4f}",
                      highlight=False)

    try:
        outcomes = run_sweep(specs, out_dir, group=group, device=device, progress=on_progress)
    except (BeaconLabError, ValueError) as exc:
        fail(str(exc))
    except Cancelled:
        fail("sweep cancelled", 1)
    labels = [
        f"point-{i:03d} " + ", ".join(f"{k}={v}" for k, v in point.items()) for i, (point, _) in enumerate(points)
    ]
    failed = [(label, o.error) for label, o in zip(labels, outcomes, strict=True) if o.outcome is Outcome.FAILED]
    for label, exc in failed:
        err.print(f"[bold red]failed:[/] {label}: {failure_line(exc)}", highlight=False, markup=True, soft_wrap=True)
    if not quiet:
        rows = [{"run": label, **o.finished.result["metrics"]} for label, o in zip(labels, outcomes, strict=True)
                if o.finished is not None]
        if rows:
            show_table(metrics_table(f"sweep of {len(points)} points" + (f", {len(failed)} failed" if failed else ""),
                                    rows))
            out.print(f"results:   {out_dir}/point-*/{protocol.RESULT_FILE}", highlight=False)
    if failed:
        raise typer.Exit(1)


@cli.command()
def serve(
    api: str = typer.Option(None, envvar="BEACON_API", help=remote.API_HELP),
    token: str = typer.Option(None, envvar="BEACON_TOKEN", help="a token with the worker scope"),
    concurrency: int = typer.Option(1, min=1, max=64, help="jobs (or groups) run in parallel"),
    group: int = typer.Option(None, min=1, max=64, help="claim up to this many jobs of one sweep and train "
                              "them as one model (default: 4 on a CPU, 32 on a GPU; 1: one job at a time)"),
    once: bool = typer.Option(False, help="process one claim (a job or a group, or none) and exit"),
    device: str = typer.Option(None, help="cpu or cuda for every job (default: each spec's training.device); "
                               "the default --group and --threads follow it, else a visible GPU"),
    worker_id: str = typer.Option(None, help="default: host-pid-random"),
    work_dir: Path = typer.Option(None, help="scratch directory for job outputs"),
    heartbeat: float = typer.Option(5.0, help="seconds between heartbeats"),
    grace: float = typer.Option(10.0, help="on SIGTERM, finish a job that ends within this many seconds"),
    threads: int = typer.Option(None, min=1, envvar=THREADS_ENV, help=THREADS_HELP),
    log_level: str = typer.Option("info", help=f"one of {', '.join(logs.LEVELS)}"),
    json_logs: bool = typer.Option(False, "--json", help="log JSON lines (time, level, logger, event)"),
    progress_every: float = typer.Option(30.0, min=1.0, help="seconds between progress lines of a running job"),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="same as --log-level debug"),
):
    """Claim jobs from the service and run them until stopped (SIGTERM drains)."""
    import torch

    from worker.serve import QueueWorker

    if log_level not in logs.LEVELS:
        fail(f"--log-level {log_level!r}: one of {', '.join(logs.LEVELS)}")
    logs.configure("debug" if verbose else log_level, json_logs)
    try:  # the group size and threads for the device served from (worker.devices)
        plan = plan_serving(device, cuda_available=torch.cuda.is_available(), cpus=default_threads(),
                            concurrency=concurrency, group=group, threads=threads)
    except DeviceError as exc:
        fail(str(exc))
    use_threads(plan.threads)
    client = ServiceClient(default_api(api), token)  # a worker token: never the local submit token
    workers = [QueueWorker(client, worker_id=f"{worker_id}-{i}" if worker_id and concurrency > 1 else worker_id,
                           device=device, work_dir=work_dir, heartbeat_seconds=heartbeat, grace_seconds=grace,
                           progress_seconds=progress_every, group=plan.group)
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


def main() -> None:
    try:
        cli()
    except KeyboardInterrupt:
        sys.exit(130)
