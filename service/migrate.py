"""Run the Alembic migrations (the only way the schema is made)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config

_HERE = Path(__file__).resolve().parent
# an installed wheel carries them inside the package (setup.py); a checkout has them at its
# top level, beside the package
_PLACES = (_HERE / "migrations", _HERE.parent / "migrations")
MIGRATIONS = next((p for p in _PLACES if (p / "alembic.ini").is_file()), _PLACES[-1])


def alembic_config(url: str) -> Config:
    cfg = Config(str(MIGRATIONS / "alembic.ini"))
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["url"] = url
    return cfg


def upgrade(url: str, revision: str = "head") -> None:
    command.upgrade(alembic_config(url), revision)
