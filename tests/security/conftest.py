"""Security findings reproduced against the real app, on SQLite and on PostgreSQL."""

from tests.service.conftest import (  # noqa: F401 (fixtures)
    client,
    database_url,
    make_client,
    migrated_url,
    sqlite_template,
)
