"""Finding 4: a write is acknowledged only after its commit, and a commit the database
refuses is an error response, never a 2xx."""

from __future__ import annotations

import httpx
import pytest
from sqlalchemy import create_engine, text

from tests.conftest import reset_postgres
from tests.security.helpers import claim, held, result_doc, submit
from tests.service.helpers import SUBMIT, WORKER, running_service


def refuse_success_at_commit(database_url: str) -> None:
    """A trigger that refuses a job's move to 'succeeded' — on PostgreSQL deferred to COMMIT
    itself, so only a service that commits before answering can report it."""
    engine = create_engine(database_url)
    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("""
                CREATE FUNCTION refuse_success() RETURNS trigger AS $$
                BEGIN RAISE EXCEPTION 'refused at commit' USING ERRCODE = 'check_violation'; END
                $$ LANGUAGE plpgsql"""))
            conn.execute(text("""
                CREATE CONSTRAINT TRIGGER refuse_success AFTER UPDATE ON jobs DEFERRABLE INITIALLY DEFERRED
                FOR EACH ROW WHEN (NEW.state = 'succeeded') EXECUTE FUNCTION refuse_success()"""))
        else:
            conn.execute(text("""
                CREATE TRIGGER refuse_success BEFORE UPDATE OF state ON jobs WHEN NEW.state = 'succeeded'
                BEGIN SELECT RAISE(ABORT, 'refused at commit'); END"""))
    engine.dispose()


def test_a_refused_commit_is_an_error_not_a_204(client, migrated_url):
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client)
    refuse_success_at_commit(migrated_url)
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", json={"result": result_doc(job, {"rmse": 0.1})},
                      headers=held(job))
    assert res.status_code == 409, res.text
    run = client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()
    assert run["state"] == "running" and run["rmse"] is None  # nothing half-stored
    # the worker still holds the job and can report the failure
    assert client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                       json={"error": "could not store", "retryable": False}).status_code == 204


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_read_your_writes_over_http_on_postgres(pg_url, tmp_path):
    reset_postgres(pg_url)
    misses = 0
    with running_service(pg_url, tmp_path / "art") as (url, _proc), httpx.Client(base_url=url, timeout=30) as http:
        for _ in range(100):
            made = http.post("/api/v1/experiments", json={"spec": {"preset": "smoke"}}, headers=SUBMIT)
            assert made.status_code == 201
            misses += http.get(f"/api/v1/experiments/{made.json()['id']}", headers=SUBMIT).status_code != 200
        job = http.post("/api/v1/worker/claim", json={"worker_id": "w"}, headers=WORKER).json()
        for i in range(100):
            beat = http.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job),
                             json={"metrics": [{"name": "mse", "iteration": i, "value": 1.0}]})
            assert beat.status_code == 200
            hist = http.get(f"/api/v1/runs/{job['run_id']}/history?name=mse&max_points=100000", headers=SUBMIT)
            misses += (hist.json().get("mse", {}).get("iteration", [None])[-1] != i)
    assert misses == 0
