"""Issue #15: the service's errors, job states and token scopes are declared once.

- every ``ServiceError`` subclass reaches the client with its status, through the real app
  (the one handler renders each; a new subclass without a case here fails the test);
- the jobs table's CHECK constraint, written from ``JobState``, refuses any other state;
- a token scope that is not a ``Scope`` is refused by the settings, and a route requiring
  an undeclared scope stops ``create_app``."""

from __future__ import annotations

import json
import re
import shutil
from typing import Annotated

import pytest
from fastapi import APIRouter, Depends
from pydantic import ValidationError
from sqlalchemy import create_engine, text
from sqlalchemy.exc import IntegrityError

from beaconlib import JobState
from service import app as app_module
from service.app import create_app
from service.auth import require
from service.errors import (
    ArtifactError,
    Busy,
    Conflict,
    Forbidden,
    Invalid,
    LeaseLost,
    NotFound,
    PayloadTooLarge,
    ServiceError,
    SpecInvalid,
    StoreUnavailable,
    TooManyRequests,
    Unauthorized,
)
from service.models import Base, Job
from service.settings import TOKEN_SCOPES, Scope, Settings
from tests.security.helpers import SMOKE, claim, held, submit, upload
from tests.service.conftest import make_client
from tests.service.helpers import SUBMIT, TOKENS, WORKER
from tests.service.test_migrations import insert_experiment_and_run

STATUS = {Unauthorized: 401, Forbidden: 403, NotFound: 404, Conflict: 409, LeaseLost: 409, PayloadTooLarge: 413,
          Invalid: 422, SpecInvalid: 422, ArtifactError: 422, StoreUnavailable: 503, Busy: 503,
          TooManyRequests: 429}


def subclasses(cls: type) -> set[type]:
    return {c for sub in cls.__subclasses__() for c in {sub, *subclasses(sub)}}


@pytest.fixture
def recorded(sqlite_template, tmp_path):
    """A client of the real app on a migrated SQLite copy, and the ServiceError classes its
    handler rendered, in order."""
    path = tmp_path / "beacon.db"
    shutil.copyfile(sqlite_template, path)
    client = make_client(f"sqlite:///{path}", tmp_path, max_heartbeat_points=1)
    handler = client.app.exception_handlers[ServiceError]
    raised: list[type] = []

    async def recording(request, exc):
        raised.append(type(exc))
        return await handler(request, exc)

    client.app.exception_handlers[ServiceError] = recording  # before the first request builds the stack
    with client:
        yield client, raised


def _unauthorized(client):
    res = client.get("/api/v1/runs")
    assert res.headers["www-authenticate"] == "Bearer"
    return res, "authentication required: send 'Authorization: Bearer <token>'"


def _forbidden(client):
    return client.get("/api/v1/runs", headers=WORKER), "token lacks the 'read' scope"


def _private(client):
    run_id = submit(client)["runs"][0]["id"]
    res = client.get(f"/api/v1/runs/{run_id}/artifacts/checkpoint.pt", headers=SUBMIT)
    return res, "checkpoint.pt is private: only an admin token may read it"


def _not_found(client):
    return client.get("/api/v1/maps/nowhere", headers=SUBMIT), "map 'nowhere' not found"


def _conflict(client):
    return client.delete("/api/v1/maps/map1", headers=SUBMIT), "built-in maps cannot be deleted"


def _lease_lost(client):
    res = client.post("/api/v1/worker/jobs/1/release", json={}, headers={**WORKER, "X-Lease-Token": "forged"})
    return res, "job 1 is not held by this lease token"


def _too_large(client):
    submit(client)
    job = claim(client)
    points = [{"name": "mse", "iteration": i, "value": 1.0} for i in range(2)]
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", json={"metrics": points}, headers=held(job))
    return res, "2 metric points in one heartbeat; at most 1: send them over several"


def _invalid(client):
    res = client.post("/api/v1/maps", headers=SUBMIT, json={"name": "bad", "width": -1, "height": 1, "walls": [],
                                                            "sites": {"nx": 2, "ny": 2}})
    return res, [{"loc": ["body", "width"], "msg": "must be in (0, 1e+06], got -1.0", "type": "value_error"}]


def _spec_invalid(client):
    res = client.post("/api/v1/experiments", json={"spec": {**SMOKE, "map": "nowhere"}}, headers=SUBMIT)
    assert res.json()["detail"][0]["loc"] == ["body", "spec", "map"]
    return res, None


def _artifact_name(client):
    res = client.get("/api/v1/runs/1/artifacts/a..b", headers=SUBMIT)
    return res, [{"loc": ["path", "name"], "type": "value_error",
                  "msg": "artifact name must be 1-200 of [A-Za-z0-9._-], no path separators or '..'"}]


def _store_unavailable(client, tmp_path):
    submit(client)
    job = claim(client)
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("")
    client.app.state.store.root = blocked
    res = upload(client, job, "result.json", b"{}")
    assert res.json()["detail"].startswith("artifact store not writable")
    return res, None


def _busy(client):
    slots, taken = client.app.state.upload_slots, 0
    while slots.acquire(blocking=False):  # every upload slot held, as by uploads being read
        taken += 1
    try:
        res = client.post("/api/v1/maps/upload", params={"name": "plan"}, headers=SUBMIT,
                          files={"file": ("plan.txt", b"1 1\n", "text/plain")})
    finally:
        for _ in range(taken):
            slots.release()
    assert taken == 2 and res.headers["retry-after"] == "5"
    return res, "2 uploads are being read; retry shortly"


def _too_many(client):
    """An anonymous reader (anonymous reads on) past a bucket of one request."""
    from service.ratelimit import Buckets  # noqa: PLC0415

    client.app.state.settings = client.app.state.settings.model_copy(update={"anonymous_read": True})
    client.app.state.anonymous_limit = Buckets(burst=1, per_second=0.0)
    assert client.get("/api/v1/runs").status_code == 200
    res = client.get("/api/v1/runs")
    assert res.headers["retry-after"] == "3600"
    return res, None


CASES = [(Unauthorized, _unauthorized), (Forbidden, _forbidden), (Forbidden, _private), (NotFound, _not_found),
         (Conflict, _conflict), (LeaseLost, _lease_lost), (PayloadTooLarge, _too_large), (Invalid, _invalid),
         (SpecInvalid, _spec_invalid), (ArtifactError, _artifact_name), (StoreUnavailable, _store_unavailable),
         (Busy, _busy), (TooManyRequests, _too_many)]


def _insert_job(conn, state: str) -> None:
    running = state == JobState.RUNNING
    conn.execute(text(
        "INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, lease_owner, lease_expires_at, "
        "lease_token_sha256, cancel_requested, progress, created_at) VALUES (1, :state, 0, 1, 3, :owner, "
        ":expires, :token, false, 0, CURRENT_TIMESTAMP)"),
        {"state": state, "owner": "w" if running else None, "expires": "2030-01-01 00:00:00" if running else None,
         "token": "f" * 64 if running else None})


def test_errors_do_not_leak_tracebacks(client):
    res = client.post(
        "/api/v1/experiments", content=b"{not json", headers={**SUBMIT, "Content-Type": "application/json"}
    )
    assert res.status_code == 422 and "Traceback" not in res.text
    huge = client.post("/api/v1/experiments", content=b"x" * 100, headers={**SUBMIT, "Content-Length": str(10**9)})
    assert huge.status_code == 413


def test_every_service_error_has_a_case_and_its_status():
    assert set(STATUS) == subclasses(ServiceError)
    assert {cls for cls, _ in CASES} == set(STATUS)
    assert all(cls.status == status for cls, status in STATUS.items())


@pytest.mark.parametrize("cls, case", CASES, ids=[case.__name__.strip("_") for _, case in CASES])
def test_each_service_error_is_rendered_with_its_status_over_http(recorded, tmp_path, cls, case):
    client, raised = recorded
    res, detail = case(client, tmp_path) if case is _store_unavailable else case(client)
    assert raised[-1] is cls, raised
    assert res.status_code == STATUS[cls], res.text
    body = res.json()
    assert list(body) == ["detail"]
    if detail is not None:
        assert body["detail"] == detail


@pytest.mark.parametrize("schema", ["models", "migrations"])
def test_the_state_check_admits_every_job_state_and_nothing_else(sqlite_template, tmp_path, schema):
    """On SQLite, in tables made from the models (the CHECK text written from JobState) and
    by the migrations (their own text, which must say the same)."""
    path = tmp_path / "beacon.db"
    if schema == "migrations":
        shutil.copyfile(sqlite_template, path)
    engine = create_engine(f"sqlite:///{path}")
    if schema == "models":
        Base.metadata.create_all(engine)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
    for state in JobState:
        with engine.begin() as conn:
            _insert_job(conn, state.value)
            conn.execute(text("DELETE FROM jobs"))
    for bad in ("exploded", "QUEUED", "done", ""):
        with pytest.raises(IntegrityError, match="ck_jobs_state"), engine.begin() as conn:
            _insert_job(conn, bad)
    engine.dispose()


def test_the_migrated_state_check_is_the_one_written_from_the_enum(sqlite_template):
    """Alembic's comparison does not look into CHECK constraints: a state added to JobState
    without a migration shows here."""
    engine = create_engine(f"sqlite:///{sqlite_template}")
    with engine.connect() as conn:
        table_sql = conn.execute(text("SELECT sql FROM sqlite_master WHERE name = 'jobs'")).scalar()
    engine.dispose()
    check = next(c for c in Job.__table__.constraints if c.name == "ck_jobs_state")
    assert str(check.sqltext) == "state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')"
    assert str(check.sqltext) in table_sql


@pytest.mark.parametrize("scopes", [["read"], ["submit", "root"], ["Admin"]])
def test_a_token_scope_that_is_not_declared_is_refused(scopes, monkeypatch):
    unknown = sorted(set(scopes) - {s.value for s in TOKEN_SCOPES})
    message = re.escape(f"unknown scope(s) {unknown!r}; scopes are submit, worker, admin")
    with pytest.raises(ValidationError, match=message):
        Settings(tokens={"t0ken": scopes})
    monkeypatch.setenv("BEACON_TOKENS", json.dumps({"t0ken": scopes}))  # as the service reads them
    with pytest.raises(ValidationError, match=message):
        Settings()


def test_declared_token_scopes_are_kept_as_scopes():
    settings = Settings(tokens=TOKENS)
    assert {s for scopes in settings.tokens.values() for s in scopes} == set(TOKEN_SCOPES)
    assert all(isinstance(s, Scope) for scopes in settings.tokens.values() for s in scopes)


def test_a_route_requiring_an_undeclared_scope_stops_create_app(monkeypatch, tmp_path):
    rogue = APIRouter(prefix="/rogue")

    @rogue.get("")
    def rogue_route(_: Annotated[frozenset, Depends(require("sudo"))]):
        return {}

    monkeypatch.setattr(app_module, "AREAS", (*app_module.AREAS, rogue))
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}", artifact_dir=tmp_path / "a", tokens=TOKENS)
    with pytest.raises(RuntimeError, match=r"/api/v1/rogue requires the scope 'sudo', which is not declared"):
        create_app(settings)
    monkeypatch.setattr(app_module, "AREAS", app_module.AREAS[:-1])
    create_app(settings)  # the real routes pass


def test_a_lookup_that_finds_nothing_is_a_404_naming_what():
    from service.errors import NotFound

    assert NotFound.unless(0, "zero") == 0  # found, even when falsy
    with pytest.raises(NotFound) as caught:
        NotFound.unless(None, "run 7")
    assert caught.value.status == 404 and caught.value.detail == "run 7 not found"
