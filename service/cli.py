"""``beacon-service``: run the API server or the migrations."""

from __future__ import annotations

import typer
import uvicorn

from service.app import create_app
from service.migrate import upgrade
from service.settings import get_settings

cli = typer.Typer(add_completion=False, help="Beacon Lab service (REST API, queue, artifacts).")


@cli.command()
def serve(host: str = typer.Option(None, help="default: BEACON_HOST"),
          port: int = typer.Option(None, help="default: BEACON_PORT"),
          workers: int = typer.Option(None, min=1, help="server processes; default: BEACON_WORKERS")):
    """Migrate the database and serve the API with uvicorn."""
    settings = get_settings()
    host, port, workers = host or settings.host, port or settings.port, workers or settings.workers
    if workers == 1:
        uvicorn.run(create_app(settings), host=host, port=port, log_level="warning")
        return
    upgrade(settings.database_url)  # once, before the processes start
    uvicorn.run("service.app:create_served_app", factory=True, workers=workers, host=host, port=port,
                log_level="warning")


@cli.command()
def migrate():
    """Upgrade the database to the latest schema."""
    upgrade(get_settings().database_url)
    typer.echo("database at head")


def main() -> None:
    cli()
