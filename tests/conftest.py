import os
import uuid
from contextlib import contextmanager

import pytest

# the server to make scratch databases on; each test session (and each benchmark) makes its
# own database with a random name and drops it at the end, so two runs on one machine never
# share or drop each other's schema
SERVER_URL = os.environ.get("BEACON_TEST_POSTGRES_SERVER", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def _driver_url(url: str) -> str:
    return url.replace("postgresql+psycopg", "postgresql")


def postgres_available() -> bool:
    try:
        import psycopg

        with psycopg.connect(_driver_url(SERVER_URL), connect_timeout=3):
            return True
    except Exception:
        return False


@contextmanager
def scratch_database(prefix: str = "beacon_test"):
    """A new, empty PostgreSQL database (random name) for the caller alone; dropped after."""
    import psycopg

    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(_driver_url(SERVER_URL), autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield SERVER_URL.rsplit("/", 1)[0] + "/" + name
    finally:
        with psycopg.connect(_driver_url(SERVER_URL), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def pg_url():
    if not postgres_available():
        if os.environ.get("CI") == "true":
            pytest.fail("PostgreSQL must be reachable when CI=true (" + SERVER_URL + ")")
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable; skipping PostgreSQL tests")
    with scratch_database() as url:
        yield url


def reset_postgres(url: str) -> None:
    """Empty a database this process made (``scratch_database``): never another's."""
    from sqlalchemy import create_engine, text

    assert "beacon_" in url.rsplit("/", 1)[-1], "reset_postgres only empties scratch databases"
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("DROP SCHEMA public CASCADE"))
        conn.execute(text("CREATE SCHEMA public"))
    engine.dispose()
