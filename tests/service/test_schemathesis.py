"""Property-based fuzzing of the whole OpenAPI surface, on SQLite and PostgreSQL: no input
yields a 5xx — one call at a time, and as stateful sequences that follow the schema's links
(submit -> run -> its files; claim -> heartbeat / upload / complete with the lease token)."""

import os

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from sqlalchemy import create_engine, text

from service.app import create_app
from service.migrate import upgrade
from service.settings import Settings
from tests.conftest import reset_postgres
from tests.service.helpers import TOKENS

pytestmark = pytest.mark.slow  # thousands of generated requests on both databases

ADMIN = "Bearer adm-token"
# Random inputs locally (each run explores new ones); in CI the same inputs every run, so a
# red CI always means a change broke something, not that the fuzzer got lucky
DERANDOMIZE = os.environ.get("CI") == "true"


@pytest.fixture(params=["sqlite", "postgres"])
def fuzz_schema(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'fuzz.db'}"
    else:
        url = request.getfixturevalue("pg_url")
        reset_postgres(url)
    upgrade(url)
    app = create_app(Settings(database_url=url, artifact_dir=tmp_path / "art", tokens=TOKENS), migrate=False)
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    schema.database_url = url

    @schema.hook
    def before_generate_body(context, strategy):
        # random bodies are nearly always refused; mixing in valid ones lets a sequence get past
        # a submit or a complete to the calls behind it
        valid = VALID_BODIES.get((context.operation.method.upper(), context.operation.path))
        return strategy if valid is None else st.one_of(strategy, valid)

    return schema


VALID_BODIES = {
    ("POST", "/api/v1/experiments"): st.fixed_dictionaries(
        {"spec": st.fixed_dictionaries({"preset": st.just("smoke"), "seed": st.integers(0, 2**31 - 1)}),
         "priority": st.integers(-1000, 1000)},
        optional={"sweep": st.fixed_dictionaries({"seed": st.lists(st.integers(0, 9), min_size=1, max_size=3)})}),
    ("POST", "/api/v1/worker/claim"): st.fixed_dictionaries({"worker_id": st.sampled_from(["w1", "w2"])}),
    ("POST", "/api/v1/worker/jobs/{job_id}/complete"): st.fixed_dictionaries({"result": st.fixed_dictionaries({
        "kind": st.just("localization"), "spec": st.just({"preset": "smoke"}), "history": st.just({"iteration": []}),
        "timing": st.just({}), "environment": st.just({"versions": {}, "device": "cpu", "seed": 0}),
        "metrics": st.fixed_dictionaries({"rmse": st.floats(0, 10), "max_error": st.floats(0, 10)})})}),
}


def test_no_server_errors_one_call_at_a_time(fuzz_schema):
    failures = []
    for result in fuzz_schema.get_all_operations():

        @given(case=result.ok().as_strategy())
        @settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck), derandomize=DERANDOMIZE,
                  database=None)
        def call(case):
            case.headers = {**(case.headers or {}), "Authorization": ADMIN}
            response = case.call()
            if response.status_code >= 500:
                failures.append((case.method, case.formatted_path, response.status_code, response.text[:300]))

        call()
    assert failures == []


def test_no_server_errors_along_the_links(fuzz_schema):
    reached = set()  # operations that answered 2xx: only a followed link gets a job's calls that far

    engine = create_engine(fuzz_schema.database_url)

    class Workflow(fuzz_schema.as_state_machine()):
        def setup(self):
            # every scenario starts from the migrated, empty database: a sequence's outcome
            # depends only on its own calls, so hypothesis can replay it
            with engine.begin() as conn:
                for table in ("metric_points", "artifacts", "jobs", "runs", "experiments"):
                    conn.execute(text(f"DELETE FROM {table}"))
                conn.execute(text("DELETE FROM maps WHERE NOT builtin"))

        def before_call(self, case):
            case.headers = {**(case.headers or {}), "Authorization": ADMIN}

        def after_call(self, response, case):
            if response.status_code < 300:
                reached.add(f"{case.method} {case.operation.path}")

        def validate_response(self, response, case, **kwargs):
            assert response.status_code < 500, (case.method, case.formatted_path, response.status_code,
                                                response.text[:300])

    Workflow.run(settings=settings(max_examples=100, stateful_step_count=10, deadline=None, database=None,
                                   phases=[Phase.generate], suppress_health_check=list(HealthCheck),
                                   derandomize=DERANDOMIZE))
    engine.dispose()
    print(sorted(reached))
    followed = {"GET /api/v1/experiments/{experiment_id}", "GET /api/v1/runs/{run_id}", "POST /api/v1/worker/claim"}
    assert followed <= reached, followed - reached
