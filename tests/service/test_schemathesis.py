"""Property-based fuzzing of the whole OpenAPI surface: no input yields a 5xx."""

import os

import schemathesis
from hypothesis import HealthCheck, settings

from service.app import create_app
from service.settings import Settings
from tests.service.helpers import TOKENS


def _app(tmp_dir):
    return create_app(Settings(database_url=f"sqlite:///{tmp_dir}/fuzz.db", artifact_dir=f"{tmp_dir}/art",
                               tokens=TOKENS))


import tempfile  # noqa: E402

_tmp = tempfile.mkdtemp(prefix="beacon-fuzz-")
app = _app(_tmp)
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@schema.parametrize()
# Random inputs locally (each run explores new ones); in CI the same inputs every run, so a
# red CI always means a change broke something, not that the fuzzer got lucky
@settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck),
          derandomize=os.environ.get("CI") == "true")
def test_no_server_errors(case):
    from service.migrate import upgrade

    upgrade(f"sqlite:///{_tmp}/fuzz.db")
    case.headers = {**(case.headers or {}), "Authorization": "Bearer adm-token"}
    response = case.call()
    assert response.status_code < 500, (case.method, case.path, response.status_code, response.text[:300])
