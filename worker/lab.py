"""``beacon-lab``: a local service on SQLite and its workers in one command.

    beacon-lab up [--workers 2]     start them in the background; prints the URLs and where the token is
    beacon-lab status               what is running
    beacon-lab down                 stop them (workers checkpoint and hand their jobs back first)
    beacon-lab slurm --api URL      workers on a Slurm cluster, as an sbatch array (worker.slurm)
"""

from __future__ import annotations

import os
from pathlib import Path

import typer

from worker import local
from worker import slurm as slurm_launch
from worker.console import err, fail, out

cli = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="A local Beacon Lab: the service on SQLite and its workers, in the background.")


@cli.command()
def up(workers: int = typer.Option(1, min=0, max=16, help="local workers"),
       port: int = typer.Option(8000, min=0, max=65535, help="the service's port (another is taken if it is busy)"),
       threads: int = typer.Option(None, min=1, help="CPU threads per worker (default: shared out)")):
    """Start the service and its workers; client commands then need no --api or --token."""
    try:
        record, _token = local.start(workers=workers, port=port, threads=threads)
    except (RuntimeError, OSError) as exc:
        fail(str(exc), 1)
    folder = local.home()
    out.print(f"Beacon Lab is up: {record.api} with {workers} worker(s)", highlight=False)
    out.print(f"  pages       {record.api}/ui (sign in with the token below)", highlight=False)
    out.print(f"  API docs    {record.api}/docs", highlight=False)
    out.print(f"  token       {folder / local.TOKEN_FILE} (submit scope; client commands read it)", highlight=False)
    out.print(f"  logs        {folder}/service.log, worker-N.log", highlight=False)
    out.print("  try         beacon-worker submit examples/learned_map1.json --preset smoke --wait", highlight=False)
    out.print("  stop        beacon-lab down", highlight=False)


@cli.command()
def status():
    """Whether a local service is running, and where."""
    record = local.LocalService.read()
    if record is None:
        out.print("no local service (beacon-lab up starts one)")
        raise typer.Exit(1)
    alive = record.alive()
    state = "running" if record.service_pid in alive else "stopped"
    out.print(f"{record.api}: service {state}, {sum(p in alive for p in record.worker_pids)} of "
              f"{len(record.worker_pids)} worker(s) running", highlight=False)
    raise typer.Exit(0 if state == "running" else 1)


@cli.command()
def down(timeout: float = typer.Option(60.0, help="seconds the workers get to checkpoint and hand back")):
    """Stop the workers (they checkpoint and hand their jobs back), then the service."""
    record = local.stop(timeout)
    if record is None:
        err.print("no local service was running")
        return
    out.print(f"stopped the service at {record.api} and {len(record.worker_pids)} worker(s)", highlight=False)


@cli.command()
def slurm(api: str = typer.Option(..., envvar="BEACON_API", help="the service's URL as the compute nodes reach it"),
          count: int = typer.Option(1, min=1, max=10000, help="workers (array tasks)"),
          partition: str = typer.Option(None, help="Slurm partition (default: the cluster's default)"),
          gpus: int = typer.Option(0, min=0, max=16, help="GPUs per worker (the worker then runs --device cuda)"),
          threads: int = typer.Option(1, min=1, max=512, help="CPU threads per worker (--cpus-per-task)"),
          time_limit: str = typer.Option("04:00:00", "--time", help="each worker's time limit (Slurm's --time)"),
          signal_lead: int = typer.Option(120, help="seconds before the time limit that a worker gets SIGTERM "
                                          "to checkpoint and hand its job back"),
          token_file: Path = typer.Option(None, help="a file (mode 600) holding the worker token; default: "
                                          "$BEACON_TOKEN, written to such a file under $BEACON_HOME/slurm"),
          name: str = typer.Option("beacon-worker", help="the Slurm job name"),
          log_dir: Path = typer.Option(Path("slurm-logs"), help="the workers' logs (on a shared filesystem)"),
          group: int = typer.Option(None, min=1, max=64, help="the workers' --group (default: theirs)"),
          sbatch_arg: list[str] = typer.Option(None, help="another sbatch option, e.g. --account=lab (repeatable)"),
          dry_run: bool = typer.Option(False, "--dry-run", help="print the script; submit nothing")):
    """Submit COUNT beacon-worker serve processes to Slurm as one job array."""
    folder = local.home() / "slurm"
    try:
        if token_file is not None:
            token_path = slurm_launch.check_token_file(token_file)
        elif dry_run:
            token_path = folder / "worker-token-<written on submit>"
        elif os.environ.get(slurm_launch.TOKEN_ENV, "").strip():
            token_path = slurm_launch.write_token_file(folder, os.environ[slurm_launch.TOKEN_ENV])
        else:
            fail("--token-file: give the worker token's file (mode 600), or set BEACON_TOKEN")
        launch = slurm_launch.SlurmLaunch(api=api, token_file=token_path, count=count, partition=partition, gpus=gpus,
                                          threads=threads, time_limit=time_limit, signal_lead=signal_lead, name=name,
                                          log_dir=log_dir, group=group, sbatch_args=list(sbatch_arg or ()))
        if dry_run:
            out.print(launch.script(), end="", highlight=False, markup=False)
            return
        job_id = slurm_launch.submit(launch, folder)
    except slurm_launch.LaunchError as exc:
        fail(str(exc))
    out.print(f"submitted job array {job_id}: {count} worker(s) serving {api}", highlight=False)
    out.print(f"  logs   {launch.log_dir.resolve()}/{name}-{job_id}_N.log", highlight=False)
    out.print(f"  stop   scancel {job_id} (each worker hands its job back first)", highlight=False)


def main() -> None:
    cli()
