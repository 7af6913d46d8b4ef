"""``beacon-service``: run the API server or the migrations."""

from __future__ import annotations

import os

import typer
import uvicorn

from service.app import create_app
from service.logs import LEVELS, configure_logging
from service.migrate import upgrade
from service.serving import uvicorn_options
from service.settings import get_settings

# what ``serve`` chose, for server processes started afresh by uvicorn (``--workers`` > 1)
LOG_LEVEL_ENV, LOG_JSON_ENV = "BEACON_LOG_LEVEL", "BEACON_LOG_JSON"

cli = typer.Typer(add_completion=False, help="Beacon Lab service (REST API, queue, artifacts).")


@cli.command()
def serve(host: str = typer.Option(None, help="default: BEACON_HOST"),
          port: int = typer.Option(None, help="default: BEACON_PORT"),
          workers: int = typer.Option(None, min=1, help="server processes; default: BEACON_WORKERS"),
          log_level: str = typer.Option("info", envvar=LOG_LEVEL_ENV, help=f"one of {', '.join(LEVELS)}"),
          json_logs: bool = typer.Option(False, "--json", envvar=LOG_JSON_ENV,
                                         help="log JSON lines (time, level, event and its fields)")):
    """Migrate the database and serve the API with uvicorn; one log line per event."""
    try:
        configure_logging(log_level, json_logs)
    except ValueError as exc:
        typer.echo(f"error: --log-level: {exc}", err=True)
        raise typer.Exit(2) from None
    os.environ[LOG_LEVEL_ENV], os.environ[LOG_JSON_ENV] = log_level, "1" if json_logs else ""
    settings = get_settings()
    host, port, workers = host or settings.host, port or settings.port, workers or settings.workers
    settings = settings.model_copy(update={"host": host, "port": port})
    options = uvicorn_options(settings)  # header deadline, keep-alive, worker start-up time
    if workers == 1:
        uvicorn.run(create_app(settings), host=host, port=port, **options)
        return
    upgrade(settings.database_url)  # once, before the processes start
    uvicorn.run("service.app:create_served_app", factory=True, workers=workers, host=host, port=port, **options)


@cli.command()
def migrate():
    """Upgrade the database to the latest schema."""
    upgrade(get_settings().database_url)
    typer.echo("database at head")


def main() -> None:
    cli()
