"""Finding 1 (forged results) and the token findings of 7: a lease is proved by its token,
a token only by its scope."""

from __future__ import annotations

from sqlalchemy import create_engine, text

from tests.security.helpers import OTHER_WORKER, SMOKE, claim, held, result_doc, submit, upload
from tests.service.helpers import ADMIN, SUBMIT, WORKER


def job_calls(job):
    return [
        ("post", "heartbeat", {"worker_id": "victim", "progress": 0.5}),
        ("post", "complete", {"worker_id": "victim", "result": result_doc(job, {"rmse": 0.0})}),
        ("post", "fail", {"worker_id": "victim", "error": "forged", "retryable": False}),
        ("post", "release", {"worker_id": "victim"}),
    ]


def test_another_worker_token_cannot_touch_a_held_job(client):
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client, "victim")
    base = f"/api/v1/worker/jobs/{job['job_id']}"
    forged = {"lease_token": "A" * 43}
    for method, call, body in job_calls(job):
        # the victim's worker id, shown to readers, proves nothing; nor does another token
        for headers in (held(forged, OTHER_WORKER), held(forged, WORKER)):
            res = getattr(client, method)(f"{base}/{call}", json=body, headers=headers)
            assert res.status_code == 409, (call, res.status_code, res.text)
        assert getattr(client, method)(f"{base}/{call}", json=body, headers=OTHER_WORKER).status_code == 422
    assert upload(client, job, "result.json", b"{}", headers=held(forged, OTHER_WORKER)).status_code == 409
    assert client.get(f"{base}/checkpoint", headers=held(forged, OTHER_WORKER)).status_code == 409
    # nothing changed: the run is running, unmeasured, and the real worker completes it
    run = client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()
    assert run["state"] == "running" and run["rmse"] is None
    assert client.get(f"/api/v1/runs/{run_id}/artifacts", headers=SUBMIT).json() == []
    done = client.post(f"{base}/complete", json={"result": result_doc(job, {"rmse": 0.25})}, headers=held(job))
    assert done.status_code == 204
    assert client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()["rmse"] == 0.25


def test_the_lease_token_of_an_earlier_attempt_holds_nothing(client):
    submit(client)
    first = claim(client, "w")
    client.post(f"/api/v1/worker/jobs/{first['job_id']}/release", json={}, headers=held(first))
    second = claim(client, "w")  # same job, same worker id, new attempt
    assert second["job_id"] == first["job_id"] and second["lease_token"] != first["lease_token"]
    assert len(second["lease_token"]) >= 22  # >= 128 random bits, URL-safe base64
    stale = client.post(f"/api/v1/worker/jobs/{first['job_id']}/heartbeat", json={}, headers=held(first))
    assert stale.status_code == 409
    assert client.post(f"/api/v1/worker/jobs/{second['job_id']}/heartbeat", json={},
                       headers=held(second)).status_code == 200


def test_lease_tokens_are_stored_only_as_digests(client, migrated_url):
    submit(client)
    job = claim(client)
    engine = create_engine(migrated_url)
    with engine.connect() as conn:
        row = conn.execute(text("SELECT lease_token_sha256 FROM jobs WHERE id = :i"), {"i": job["job_id"]}).one()
    engine.dispose()
    import hashlib

    assert row[0] == hashlib.sha256(job["lease_token"].encode()).hexdigest()
    assert job["lease_token"] not in client.get(f"/api/v1/runs/{job['run_id']}", headers=ADMIN).text


def test_idempotency_keys_belong_to_their_token(database_url, tmp_path):
    from tests.security.conftest import make_client

    tokens = {"alice": ["submit"], "bob": ["submit"]}
    with make_client(database_url, tmp_path, tokens=tokens) as client:
        key = {"Idempotency-Key": "shared-key"}
        a = client.post("/api/v1/experiments", json={"spec": SMOKE}, headers={"Authorization": "Bearer alice", **key})
        b = client.post("/api/v1/experiments", json={"spec": SMOKE}, headers={"Authorization": "Bearer bob", **key})
        assert a.status_code == 201 and b.status_code == 201
        assert a.json()["id"] != b.json()["id"]  # bob does not get alice's experiment
        again = client.post(
            "/api/v1/experiments", json={"spec": SMOKE}, headers={"Authorization": "Bearer alice", **key}
        )
        assert again.status_code == 200 and again.json()["id"] == a.json()["id"]


def test_a_worker_token_reaches_the_worker_endpoints_only(client):
    run_id = submit(client)["runs"][0]["id"]
    for path in ("/api/v1/runs", f"/api/v1/runs/{run_id}", "/api/v1/experiments", "/api/v1/maps",
                 "/api/v1/leaderboard", f"/api/v1/runs/{run_id}/artifacts"):
        assert client.get(path, headers=WORKER).status_code == 403, path
    assert client.post("/api/v1/worker/claim", json={"worker_id": "w"}, headers=WORKER).status_code == 200


def test_a_finished_run_keeps_only_the_files_of_the_lease_that_finished_it(client):
    run_id = submit(client)["runs"][0]["id"]
    attacker = claim(client, "attacker", headers=OTHER_WORKER)
    for name in ("result-v2.json", "result.json", "checkpoint.pt"):
        assert upload(client, attacker, name, b'{"metrics": {"rmse": 0.0001}}',
                      headers=held(attacker, OTHER_WORKER)).status_code == 201
    client.post(f"/api/v1/worker/jobs/{attacker['job_id']}/release", json={}, headers=held(attacker, OTHER_WORKER))
    honest = claim(client, "honest")
    assert honest["attempt"] == attacker["attempt"]  # a release does not count: the number is reused...
    assert upload(client, honest, "result.json", b'{"metrics": {"rmse": 0.9}}').status_code == 201
    assert client.post(f"/api/v1/worker/jobs/{honest['job_id']}/complete", headers=held(honest),
                       json={"result": result_doc(honest, {"rmse": 0.9})}).status_code == 204
    files = {a["name"]: a for a in client.get(f"/api/v1/runs/{run_id}/artifacts", headers=ADMIN).json()}
    assert set(files) == {"result.json"}  # ...the lease is not: the earlier holder's files are gone
    assert client.get(f"/api/v1/runs/{run_id}/artifacts/result.json", headers=ADMIN).json()["metrics"]["rmse"] == 0.9


def test_a_retry_starts_without_the_old_checkpoint(client):
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client)
    assert upload(client, job, "checkpoint.pt", b"state").status_code == 201
    client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                json={"error": "boom", "retryable": False})
    assert client.post(f"/api/v1/runs/{run_id}/retry", headers=SUBMIT).status_code == 200
    again = claim(client)
    assert again["checkpoint"] is None and again["checkpoint_sha256"] is None


def test_a_completed_run_keeps_the_history_of_its_result_not_an_earlier_leases(client):
    run_id = submit(client)["runs"][0]["id"]
    attacker = claim(client, "attacker", headers=OTHER_WORKER)
    client.post(f"/api/v1/worker/jobs/{attacker['job_id']}/heartbeat", headers=held(attacker, OTHER_WORKER), json={
        "metrics": [{"name": "mse", "iteration": i, "value": 0.001} for i in range(3)]
        + [{"name": "planted", "iteration": 0, "value": 42.0}]})
    client.post(f"/api/v1/worker/jobs/{attacker['job_id']}/release", json={}, headers=held(attacker, OTHER_WORKER))
    honest = claim(client, "honest")
    doc = result_doc(honest, {"rmse": 3.0}, history={"iteration": [0, 1, 2], "mse": [5.0, 4.0, 3.0]})
    assert client.post(f"/api/v1/worker/jobs/{honest['job_id']}/complete", headers=held(honest),
                       json={"result": doc}).status_code == 204
    hist = client.get(f"/api/v1/runs/{run_id}/history", headers=SUBMIT).json()
    assert hist == {"mse": {"iteration": [0, 1, 2], "value": [5.0, 4.0, 3.0]}}


def test_a_retry_starts_with_an_empty_history(client):
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client)
    client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job),
                json={"metrics": [{"name": "mse", "iteration": 1, "value": 1.0}]})
    client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                json={"error": "boom", "retryable": False})
    assert client.post(f"/api/v1/runs/{run_id}/retry", headers=SUBMIT).status_code == 200
    assert client.get(f"/api/v1/runs/{run_id}/history", headers=SUBMIT).json() == {}
