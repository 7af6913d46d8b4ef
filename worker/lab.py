"""``beacon-lab``: a local service on SQLite and its workers in one command.

    beacon-lab up [--workers 2]     start them in the background; prints the URLs and where the token is
    beacon-lab status               what is running
    beacon-lab down                 stop them (workers checkpoint and hand their jobs back first)
"""

from __future__ import annotations

import typer

from worker import local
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


def main() -> None:
    cli()
