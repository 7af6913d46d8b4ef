"""The service's event log (service.logs): one line per event, through the real app over HTTP
(TestClient), as log records (caplog), as text and as JSON lines (configure_logging); no
bearer token, lease token, digest of either or database password in any line."""

from __future__ import annotations

import json
import logging
import shutil
import time

import pytest

from service.app import collect_artifacts
from service.logs import configure_logging, database_location, service_started
from service.settings import Settings, token_digest
from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, SUBMIT, TOKENS, claim, held, result_doc, submit

LOGGER = "beacon.service"


@pytest.fixture
def db_url(sqlite_template, tmp_path):
    path = tmp_path / "beacon.db"
    shutil.copyfile(sqlite_template, path)
    return f"sqlite:///{path}"


@pytest.fixture(autouse=True)
def restore_logging():
    """configure_logging changes the ``beacon`` logger: put it back after each test."""
    logger = logging.getLogger("beacon")
    handlers, level = list(logger.handlers), logger.level
    yield
    logger.handlers[:] = handlers
    logger.setLevel(level)


def events(caplog, name: str) -> list[dict]:
    return [r.fields for r in caplog.records if getattr(r, "event", None) == name]


def secrets(*leases: dict) -> list[str]:
    """What no log line may hold: bearer tokens, their digests, lease tokens, theirs."""
    tokens = [*TOKENS, *(job["lease_token"] for job in leases)]
    return tokens + [token_digest(t) for t in tokens]


def complete(client, job: dict):
    return client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                       json={"worker_id": "w1", "result": result_doc(job, {"rmse": 0.1, "max_error": 0.2})})


def test_start_claim_complete_and_stop_are_logged(db_url, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    with make_client(db_url, tmp_path) as client:
        [started] = events(caplog, "service.started")
        assert started["address"] == "127.0.0.1:8000" and started["database"] == "sqlite"
        assert started["tokens"] == len(TOKENS)
        run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
        job = claim(client, "w1").json()
        assert complete(client, job).status_code == 204
    [claimed] = events(caplog, "job.claimed")
    assert claimed == {"job_id": job["job_id"], "run_id": run_id, "worker_id": "w1", "attempt": 1}
    [completed] = events(caplog, "job.completed")
    assert completed == {"job_id": job["job_id"], "run_id": run_id, "worker_id": "w1", "attempt": 1, "rmse": 0.1}
    assert len(events(caplog, "service.stopped")) == 1
    assert f"job.claimed job_id={job['job_id']} run_id={run_id} worker_id=w1 attempt=1" in caplog.messages
    for line in caplog.messages:
        assert not any(secret in line for secret in secrets(job)), line


def test_a_call_the_database_rolls_back_logs_nothing(db_url, tmp_path, caplog):
    """A completion refused after the job's transition (its result is another run's spec) is
    rolled back: no job.completed line."""
    caplog.set_level(logging.INFO, logger=LOGGER)
    with make_client(db_url, tmp_path) as client:
        submit(client, {"spec": SMOKE})
        job = claim(client).json()
        wrong = result_doc({**job, "spec": {**job["spec"], "seed": job["spec"].get("seed", 0) + 1}}, {"rmse": 0.1})
        refused = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                              json={"result": wrong})
        assert refused.status_code == 422 and "is not the spec of run" in refused.text, refused.text
        assert events(caplog, "job.completed") == []
        assert complete(client, job).status_code == 204
    assert len(events(caplog, "job.completed")) == 1


def test_fail_cancel_and_release_are_logged(db_url, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    with make_client(db_url, tmp_path) as client:
        runs = submit(client, {"spec": SMOKE, "sweep": {"seed": [1, 2, 3]}}).json()["runs"]
        job = claim(client, "w1").json()
        failed = client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                             json={"error": "out of memory", "retryable": True, "traceback": "Traceback ..."})
        assert failed.status_code == 204
        again = claim(client, "w2").json()
        assert client.post(f"/api/v1/worker/jobs/{again['job_id']}/release", headers=held(again),
                           json={}).status_code == 204
        queued = next(r["id"] for r in runs if r["id"] != job["run_id"])
        assert client.post(f"/api/v1/runs/{queued}/cancel", headers=SUBMIT).status_code == 200
    [fail] = events(caplog, "job.failed")
    assert fail == {"job_id": job["job_id"], "run_id": job["run_id"], "worker_id": "w1", "attempt": 1,
                    "retry": True, "error": "out of memory"}
    [released] = events(caplog, "job.released")
    assert released == {"job_id": again["job_id"], "run_id": again["run_id"], "worker_id": "w2"}
    [cancelled] = events(caplog, "job.cancelled")
    assert cancelled["run_id"] == queued and cancelled["reason"] == "cancelled while queued"


def test_expired_leases_are_logged_requeued_then_failed(db_url, tmp_path, caplog):
    """The maintenance loop (every expiry_check_seconds) or a claim puts an expired lease back;
    past the last attempt the job fails. Either way one line each."""
    caplog.set_level(logging.INFO, logger=LOGGER)
    with make_client(db_url, tmp_path, lease_seconds=0.2, expiry_check_seconds=0.05, max_attempts=2) as client:
        submit(client, {"spec": SMOKE})
        first = claim(client, "w1").json()
        wait_for(caplog, "job.requeued")
        second = claim(client, "w2").json()
        assert second["job_id"] == first["job_id"] and second["attempt"] == 2
        wait_for(caplog, "job.failed")
    [requeued] = events(caplog, "job.requeued")
    assert requeued == {"job_id": first["job_id"], "run_id": first["run_id"], "worker_id": "w1", "attempt": 1,
                        "reason": "lease expired"}
    [failed] = events(caplog, "job.failed")
    assert failed["worker_id"] == "w2" and failed["attempt"] == 2 and failed["retry"] is False
    for line in caplog.messages:
        assert not any(secret in line for secret in secrets(first, second)), line


def wait_for(caplog, name: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not events(caplog, name):
        assert time.monotonic() < deadline, f"no {name} line"
        time.sleep(0.05)


def test_artifact_collection_is_logged(db_url, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    with make_client(db_url, tmp_path) as client:
        app = client.app
        app.state.store.save_bytes(b"bytes no row references")
        assert collect_artifacts(app.state.db, app.state.store, grace_seconds=0) == 1
        assert collect_artifacts(app.state.db, app.state.store, grace_seconds=0) == 0
    assert events(caplog, "artifacts.collected") == [{"deleted": 1, "grace_seconds": 0}]  # nothing: DEBUG


def test_json_lines(db_url, tmp_path, capsys):
    configure_logging("info", json=True)
    with make_client(db_url, tmp_path) as client:
        submit(client, {"spec": SMOKE})
        job = claim(client, "w1").json()
        assert complete(client, job).status_code == 204
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines() if line.startswith("{")]
    by_event = {line["event"]: line for line in lines}
    assert {"service.started", "job.claimed", "job.completed", "service.stopped"} <= set(by_event)
    claimed = by_event["job.claimed"]
    assert claimed["level"] == "info" and claimed["time"].endswith("Z")
    assert {k: claimed[k] for k in ("job_id", "run_id", "worker_id", "attempt")} == {
        "job_id": job["job_id"], "run_id": job["run_id"], "worker_id": "w1", "attempt": 1}
    # a record logged without an event (the service's own warnings) is a line too
    logging.getLogger(LOGGER).warning("disk %s", "low")
    [warning] = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    assert warning["event"] == "message" and warning["message"] == "disk low" and warning["level"] == "warning"
    text = json.dumps(lines)
    assert not any(secret in text for secret in secrets(job))


def test_text_lines_one_per_event(db_url, tmp_path, capsys):
    configure_logging("INFO")
    with make_client(db_url, tmp_path) as client:
        submit(client, {"spec": SMOKE})
        job = claim(client, "w 1").json()  # a value with a space is quoted
    err = capsys.readouterr().err.splitlines()
    [line] = [line for line in err if " job.claimed " in line]
    assert line.split(" ", 1)[1] == (f'INFO job.claimed job_id={job["job_id"]} run_id={job["run_id"]} '
                                     f'worker_id="w 1" attempt=1')
    try:
        raise RuntimeError("two\nlines")
    except RuntimeError:
        logging.getLogger(LOGGER).exception("boom")
    assert len(capsys.readouterr().err.splitlines()) == 1  # the traceback is quoted into the line


def test_levels():
    configure_logging("warning")
    assert logging.getLogger(LOGGER).getEffectiveLevel() == logging.WARNING
    configure_logging("trace")  # uvicorn's lowest
    assert logging.getLogger(LOGGER).getEffectiveLevel() == logging.DEBUG
    assert sum(getattr(h, "beacon_events", False) for h in logging.getLogger("beacon").handlers) == 1
    with pytest.raises(ValueError, match="unknown log level"):
        configure_logging("loud")


def test_the_start_line_never_holds_the_database_password(caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    url = "postgresql+psycopg://beacon:pa55word@db.internal:5433/beacon?password=other&sslmode=require"
    assert database_location(url) == {"database": "postgresql", "database_host": "db.internal",
                                      "database_port": 5433, "database_name": "beacon"}
    settings = Settings(database_url=url, tokens={"s3cret-token": ["submit"]})
    service_started(settings)
    [line] = caplog.messages
    assert "pa55word" not in line and "other" not in line and "s3cret" not in line
    assert token_digest("s3cret-token") not in line and "database=postgresql" in line
