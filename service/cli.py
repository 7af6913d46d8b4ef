"""``beacon-service``: run the API server or the migrations."""

from __future__ import annotations

import typer
import uvicorn

from service.settings import get_settings

cli = typer.Typer(add_completion=False, help="Beacon Lab service (REST API, queue, artifacts).")


@cli.command()
def serve(host: str = typer.Option(None, help="default: BEACON_HOST"),
          port: int = typer.Option(None, help="default: BEACON_PORT")):
    """Migrate the database and serve the API with uvicorn."""
    from service.app import create_app

    settings = get_settings()
    uvicorn.run(create_app(settings), host=host or settings.host, port=port or settings.port, log_level="warning")


@cli.command()
def migrate():
    """Upgrade the database to the latest schema."""
    from service.migrate import upgrade

    upgrade(get_settings().database_url)
    typer.echo("database at head")


def main() -> None:
    cli()
