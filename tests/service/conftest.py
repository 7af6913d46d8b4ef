import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.conftest import reset_postgres
from tests.service.helpers import TOKENS


@pytest.fixture(params=["sqlite", "postgres"])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'beacon.db'}"
    url = request.getfixturevalue("pg_url")
    reset_postgres(url)
    return url


def make_client(database_url, tmp_path, **overrides):
    settings = Settings(**{"database_url": database_url, "artifact_dir": tmp_path / "artifacts", "tokens": TOKENS,
                           **overrides})
    return TestClient(create_app(settings), raise_server_exceptions=False)


@pytest.fixture
def client(database_url, tmp_path):
    with make_client(database_url, tmp_path) as c:
        yield c
