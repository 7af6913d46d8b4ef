"""Security findings reproduced against the real app, on SQLite and on PostgreSQL."""

from tests.service.conftest import client, database_url, make_client  # noqa: F401 (fixtures)
