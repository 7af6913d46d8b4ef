import os

import pytest


def postgres_url() -> str:
    return os.environ.get("BEACON_TEST_POSTGRES", "postgresql+psycopg://postgres@127.0.0.1:5432/test")


def postgres_available() -> bool:
    try:
        import psycopg

        with psycopg.connect(postgres_url().replace("postgresql+psycopg", "postgresql"), connect_timeout=3):
            return True
    except Exception:
        return False


@pytest.fixture(scope="session")
def pg_url():
    if not postgres_available():
        if os.environ.get("CI") == "true":
            pytest.fail("PostgreSQL must be reachable when CI=true (" + postgres_url() + ")")
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable; skipping PostgreSQL tests")
    return postgres_url()


def reset_postgres(url: str) -> None:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("DROP SCHEMA public CASCADE"))
        conn.execute(text("CREATE SCHEMA public"))
    engine.dispose()
