import shutil

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.db import Database
from service.migrate import upgrade
from service.settings import Settings
from tests.conftest import reset_postgres
from tests.service.helpers import TOKENS


@pytest.fixture(params=["sqlite", "postgres"])
def database_url(request, tmp_path):
    """An empty database for the test alone: a new SQLite file, or this session's own
    PostgreSQL database, emptied (for tests that run the migrations themselves)."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'beacon.db'}"
    url = request.getfixturevalue("pg_url")
    reset_postgres(url)
    return url


@pytest.fixture(params=["sqlite", "postgres"])
def migrated_url(request, tmp_path):
    """A database at head of the test's own: a migrated SQLite file, or a copy of the
    session's migrated PostgreSQL template."""
    if request.param == "sqlite":
        path = tmp_path / "beacon.db"
        shutil.copyfile(request.getfixturevalue("sqlite_template"), path)
        return f"sqlite:///{path}"
    return request.getfixturevalue("pg_migrated_url")


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory):
    """A SQLite file migrated to head once per session (tests get copies)."""
    path = tmp_path_factory.mktemp("template") / "beacon.db"
    upgrade(f"sqlite:///{path}")
    return path


def make_client(database_url, tmp_path, **overrides):
    settings = Settings(**{"database_url": database_url, "artifact_dir": tmp_path / "artifacts", "tokens": TOKENS,
                           **overrides})
    return TestClient(create_app(settings), raise_server_exceptions=False)


@pytest.fixture
def db(migrated_url):
    """The migrated database of the test, as the service reaches it (``service.db.Database``)."""
    database = Database(migrated_url)
    yield database
    database.dispose()


@pytest.fixture
def client(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as c:
        yield c
