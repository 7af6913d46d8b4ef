import hashlib

import pytest

from tests.service.helpers import ADMIN, SUBMIT, WORKER

SMOKE = {"preset": "smoke", "name": "t"}


def submit(client, body, **headers):
    return client.post("/api/v1/experiments", json=body, headers={**SUBMIT, **headers})


def claim(client, worker="w1", caps=()):
    return client.post("/api/v1/worker/claim", json={"worker_id": worker, "capabilities": list(caps)}, headers=WORKER)


def held(job: dict, **extra) -> dict:
    """Headers of a call about a claimed job: the worker token and the claim's lease token."""
    return {**WORKER, "X-Lease-Token": job["lease_token"], **extra}


def result_doc(job: dict, metrics: dict, **sections) -> dict:
    """A result document as a worker sends it (the service checks it against the schema)."""
    return {"kind": "localization", "spec": job["spec"], "metrics": metrics, "history": {"iteration": []},
            "timing": {"total_seconds": 1.0}, "environment": {"versions": {}, "device": "cpu", "seed": 0}, **sections}


def test_health_schema_and_builtin_maps(client):
    assert client.get("/healthz").json()["status"] == "ok"
    assert "properties" in client.get("/api/v1/schemas/experiment").json()
    maps = client.get("/api/v1/maps", headers=SUBMIT).json()
    assert [m["name"] for m in maps["items"]] == ["map1", "map2", "map3"]
    m1 = client.get("/api/v1/maps/map1", headers=SUBMIT).json()
    assert len(m1["walls"]) == 89 and len(m1["sites"]) == 625


def test_map_create_validate_upload_delete(client):
    body = {"name": "lab", "width": 2.0, "height": 1.0, "walls": [[0, 0.5, 1.5, 0.5]], "sites": {"nx": 4, "ny": 2}}
    created = client.post("/api/v1/maps", json=body, headers=SUBMIT)
    assert created.status_code == 201 and created.json()["num_sites"] == 8
    assert client.post("/api/v1/maps", json=body, headers=SUBMIT).status_code == 409
    bad = client.post("/api/v1/maps", json={**body, "name": "bad", "walls": [[0, 0, 5, 0]]}, headers=SUBMIT)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "walls", "0"]
    text = "1000 700\n5 5\n0 0 1000 0\n"
    up = client.post("/api/v1/maps/upload?name=nbp-up", files={"file": ("m.txt", text)}, headers=SUBMIT)
    assert up.status_code == 201 and up.json()["width"] == 1.0
    badtxt = client.post("/api/v1/maps/upload?name=nbp-bad", files={"file": ("m.txt", "1000 700\n5 5\n0 0 x 0\n")},
                         headers=SUBMIT)
    assert badtxt.status_code == 422 and badtxt.json()["detail"][0]["loc"][:3] == ["body", "file", "line_3"]
    assert client.delete("/api/v1/maps/map1", headers=SUBMIT).status_code == 409
    assert client.delete("/api/v1/maps/lab", headers=SUBMIT).status_code == 204
    assert client.get("/api/v1/maps/lab", headers=SUBMIT).status_code == 404


def test_submit_sweep_expansion_and_validation(client):
    res = submit(client, {"spec": SMOKE, "sweep": {"training.lr": [0.01, 0.02], "seed": [1, 2, 3]}})
    assert res.status_code == 201
    runs = res.json()["runs"]
    assert len(runs) == 6 and {tuple(sorted(r["sweep_point"].items())) for r in runs} == {
        (("seed", s), ("training.lr", lr)) for s in (1, 2, 3) for lr in (0.01, 0.02)}
    run = client.get(f"/api/v1/runs/{runs[0]['id']}", headers=SUBMIT).json()
    assert run["spec"]["training"]["lr"] == 0.01 and run["state"] == "queued"
    bad = submit(client, {"spec": {**SMOKE, "training": {"lr": -1}}})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "spec", "training", "lr"]
    bad_sweep = submit(client, {"spec": SMOKE, "sweep": {"channels": [8, 0]}})
    assert bad_sweep.status_code == 422 and bad_sweep.json()["detail"][0]["loc"][:3] == ["body", "sweep", "channels"]
    unknown_map = submit(client, {"spec": {**SMOKE, "map": "nowhere"}})
    assert unknown_map.status_code == 422 and unknown_map.json()["detail"][0]["loc"] == ["body", "spec", "map"]
    # nothing was stored by the refused submissions
    assert client.get("/api/v1/runs", headers=SUBMIT).json()["total"] == 6


def test_idempotency_key(client):
    body = {"spec": SMOKE}
    first = submit(client, body, **{"Idempotency-Key": "abc"})
    again = submit(client, body, **{"Idempotency-Key": "abc"})
    assert first.status_code == 201 and again.status_code == 200 and first.json()["id"] == again.json()["id"]
    other = submit(client, {"spec": {**SMOKE, "seed": 3}}, **{"Idempotency-Key": "abc"})
    assert other.status_code == 409


def test_auth_scopes(client):
    assert client.post("/api/v1/experiments", json={"spec": SMOKE}).status_code == 401
    assert client.post("/api/v1/experiments", json={"spec": SMOKE}, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert client.post("/api/v1/experiments", json={"spec": SMOKE}, headers=WORKER).status_code == 403
    assert claim(client).status_code in (200, 204)
    assert client.post("/api/v1/worker/claim", json={"worker_id": "x"}, headers=SUBMIT).status_code == 403
    assert client.post("/api/v1/worker/claim", json={"worker_id": "x"}, headers=ADMIN).status_code in (200, 204)
    assert client.get("/api/v1/runs").status_code == 401


def test_worker_protocol_lifecycle(client):
    exp = submit(client, {"spec": SMOKE}).json()
    run_id = exp["runs"][0]["id"]
    job = claim(client).json()
    assert job["run_id"] == run_id and job["attempt"] == 1
    plan = client.get(f"/api/v1/worker/maps/{job['map_id']}", headers=WORKER).json()
    assert plan["map_version"] == job["map_version"] and plan["map"]["name"] == "map1"
    assert len(plan["map"]["walls"]) == 89
    assert client.get(f"/api/v1/worker/maps/{job['map_id']}", headers=SUBMIT).status_code == 403
    assert client.get("/api/v1/worker/maps/99999", headers=WORKER).status_code == 404
    assert claim(client, "w2").status_code == 204
    hb = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job), json={
        "worker_id": "w1", "progress": 0.5,
        "metrics": [{"name": "loss", "iteration": i, "value": 1.0 / (i + 1)} for i in range(10)]})
    assert hb.status_code == 200 and hb.json()["cancel_requested"] is False
    # a stranger cannot heartbeat the job, whatever worker id it names
    assert client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=WORKER,
                       json={"worker_id": "w1"}).status_code == 422  # no lease token at all
    assert client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held({"lease_token": "forged"}),
                       json={"worker_id": "w1"}).status_code == 409
    payload = b"rrd-bytes" * 100
    up = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/recording.rrd", content=payload,
                    headers=held(job, **{"X-Checksum-Sha256": hashlib.sha256(payload).hexdigest()}))
    assert up.status_code == 201 and up.json()["size"] == len(payload)
    bad_sum = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/x.bin", content=b"abc",
                         headers=held(job, **{"X-Checksum-Sha256": "0" * 64}))
    assert bad_sum.status_code == 422
    for evil in ("..%2Fescape", "a..b", ".hidden"):
        r = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/{evil}", content=b"x",
                       headers=held(job, **{"X-Checksum-Sha256": hashlib.sha256(b"x").hexdigest()}))
        assert r.status_code in (404, 422), evil
    result = result_doc(job, {"rmse": 0.1, "max_error": 0.2, "num_beacons": 3},
                        placement={"channels": 8, "beacons": [{"x": 0.1, "y": 0.1, "channel": 0}]},
                        error_map={"x": [0.25, 0.75], "y": [0.2, 0.5], "values": [[0.1, 0.2], [0.3, 0.4]],
                                   "metric": "rmse"},
                        history={"iteration": list(range(10)), "loss": [1.0 / (i + 1) for i in range(10)],
                                 "mse": [0.5 / (i + 1) for i in range(10)]})
    done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                       json={"worker_id": "w1", "result": result})
    assert done.status_code == 204
    run = client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()
    assert run["state"] == "succeeded" and run["rmse"] == 0.1 and run["progress"] == 1.0
    assert client.get(f"/api/v1/runs/{run_id}/placement", headers=SUBMIT).json()["beacons"][0]["channel"] == 0
    png = client.get(f"/api/v1/runs/{run_id}/error-map?format=png", headers=SUBMIT)
    assert png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
    hist = client.get(f"/api/v1/runs/{run_id}/history?max_points=4", headers=SUBMIT).json()
    # the result's history replaced the heartbeats' points, and is thinned to about max_points
    assert set(hist) == {"loss", "mse"}
    assert len(hist["loss"]["iteration"]) <= 5 and hist["loss"]["iteration"][-1] == 9
    assert hist["mse"]["iteration"] == hist["loss"]["iteration"]
    arts = client.get(f"/api/v1/runs/{run_id}/artifacts", headers=SUBMIT).json()
    assert [a["name"] for a in arts] == ["recording.rrd"]
    dl = client.get(f"/api/v1/runs/{run_id}/artifacts/recording.rrd", headers=SUBMIT)
    assert dl.content == payload
    assert client.get(f"/api/v1/runs/{run_id}/artifacts/..%2F..%2Fetc%2Fpasswd", headers=SUBMIT).status_code in (404, 422)


def test_cancel_and_retry(client):
    exp = submit(client, {"spec": SMOKE, "sweep": {"seed": [1, 2]}}).json()
    a, b = (r["id"] for r in exp["runs"])
    job = claim(client).json()
    assert job["run_id"] == a
    cancelled = client.post(f"/api/v1/runs/{b}/cancel", headers=SUBMIT).json()
    assert cancelled["state"] == "cancelled"  # queued: immediate
    running = client.post(f"/api/v1/runs/{a}/cancel", headers=SUBMIT).json()
    assert running["state"] == "running" and running["cancel_requested"] is True
    hb = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job), json={"worker_id": "w1"})
    assert hb.json()["cancel_requested"] is True
    client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                json={"worker_id": "w1", "error": "cancelled by request", "retryable": False})
    assert client.get(f"/api/v1/runs/{a}", headers=SUBMIT).json()["state"] == "cancelled"
    retried = client.post(f"/api/v1/runs/{b}/retry", headers=SUBMIT).json()
    assert retried["state"] == "queued" and retried["attempts"] == 0
    assert client.post(f"/api/v1/runs/{b}/retry", headers=SUBMIT).status_code == 409
    assert claim(client).json()["run_id"] == b


def test_fail_retryable_until_max_attempts(database_url, tmp_path):
    from tests.service.conftest import make_client

    with make_client(database_url, tmp_path, max_attempts=2) as client:
        run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
        for attempt in (1, 2):
            job = claim(client).json()
            assert job["attempt"] == attempt
            client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                        json={"worker_id": "w1", "error": "boom", "retryable": True})
        run = client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()
        assert run["state"] == "failed" and run["error"] == "boom"


def test_lease_expiry_requeues_with_attempts(database_url, tmp_path):
    import time

    from tests.service.conftest import make_client

    with make_client(database_url, tmp_path, lease_seconds=0.3, max_attempts=2, expiry_check_seconds=0.1) as client:
        run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
        first = claim(client, "dead-worker").json()

        def state_becomes(state: str) -> bool:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # the background task acts on its own; no claim needed
                if client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == state:
                    return True
                time.sleep(0.05)
            return False

        assert state_becomes("queued")
        second = claim(client, "w2").json()
        assert second["job_id"] == first["job_id"] and second["attempt"] == 2
        # the dead worker's late heartbeat is refused: its lease token was for attempt 1
        assert second["lease_token"] != first["lease_token"]
        assert client.post(f"/api/v1/worker/jobs/{first['job_id']}/heartbeat", headers=held(first),
                           json={"worker_id": "dead-worker"}).status_code == 409
        assert state_becomes("failed")  # the second lease expires too: past max_attempts


def test_run_filters_ordering_and_leaderboard(client):
    exp = submit(client, {"spec": SMOKE, "sweep": {"seed": [1, 2, 3]}}).json()
    fixed = submit(client, {"spec": {**SMOKE, "placement": {"kind": "fixed", "layout": "nbp:beacon9"},
                                     "inference": {"kind": "knn"}}}).json()
    rmses = [0.3, 0.1, 0.2, 0.15]
    for rmse in rmses:
        job = claim(client).json()
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job), json={
            "worker_id": "w1", "result": result_doc(job, {"rmse": rmse, "max_error": 2 * rmse, "num_beacons": 5})})
    ordered = client.get("/api/v1/runs?order_by=metrics.rmse&state=succeeded", headers=SUBMIT).json()["items"]
    assert [r["rmse"] for r in ordered] == sorted(rmses)
    knn = client.get("/api/v1/runs?method=nbp:beacon9/knn", headers=SUBMIT).json()
    assert knn["total"] == 1 and knn["items"][0]["experiment_id"] == fixed["id"]
    page = client.get(f"/api/v1/runs?experiment_id={exp['id']}&limit=2", headers=SUBMIT).json()
    assert len(page["items"]) == 2 and page["next_offset"] == 2 and page["total"] == 3
    board = client.get("/api/v1/leaderboard?map=map1", headers=SUBMIT).json()
    assert {(r["method"], r["rmse"]) for r in board} == {("learned/learned", 0.1), ("nbp:beacon9/knn", 0.15)}
    assert client.get("/api/v1/runs?order_by=metrics.bogus", headers=SUBMIT).status_code == 422


def test_metric_ordering_pages_through_runs_without_the_metric_last(client):
    exp = submit(client, {"spec": SMOKE, "sweep": {"seed": list(range(7))}}).json()
    rmses = [0.3, 0.1, 0.2, 0.1, 0.25]  # a tie, broken by id
    done = {}
    for rmse in rmses:
        job = claim(client).json()
        done[job["run_id"]] = rmse
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                    json={"worker_id": "w1", "result": result_doc(job, {"rmse": rmse})})
    pending = sorted(r["id"] for r in exp["runs"] if r["id"] not in done)
    assert len(pending) == 2

    def paged(order_by, limit):
        ids, offset = [], 0
        while offset is not None:
            page = client.get(f"/api/v1/runs?experiment_id={exp['id']}&order_by={order_by}&limit={limit}"
                              f"&offset={offset}", headers=SUBMIT).json()
            assert page["total"] == 7
            ids += [r["id"] for r in page["items"]]
            offset = page["next_offset"]
        return ids

    ascending = sorted(done, key=lambda i: (done[i], i)) + pending
    descending = sorted(done, key=lambda i: (-done[i], -i)) + pending[::-1]
    for limit in (1, 2, 3, 5, 50):
        assert paged("metrics.rmse", limit) == ascending, limit
        assert paged("-metrics.rmse", limit) == descending, limit
    # a page that starts past every measured run
    tail = client.get(f"/api/v1/runs?experiment_id={exp['id']}&order_by=metrics.rmse&offset=6", headers=SUBMIT).json()
    assert [r["id"] for r in tail["items"]] == pending[1:]


def test_capabilities_route_cuda_jobs(client):
    submit(client, {"spec": {**SMOKE, "training": {"device": "cuda"}}})
    assert claim(client, caps=[]).status_code == 204
    assert claim(client, caps=["cuda"]).status_code == 200


def test_errors_do_not_leak_tracebacks(client):
    res = client.post("/api/v1/experiments", content=b"{not json", headers={**SUBMIT, "Content-Type": "application/json"})
    assert res.status_code == 422 and "Traceback" not in res.text
    huge = client.post("/api/v1/experiments", content=b"x" * 100, headers={**SUBMIT, "Content-Length": str(10**9)})
    assert huge.status_code == 413


def test_service_refuses_local_file_paths_in_specs(client):
    spec = {"kind": "network-localization", "network": {"signal_csv": "/etc/passwd", "base_positions_csv": "/x"}}
    res = submit(client, {"spec": spec})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"][-1] == "signal_csv"
    by_path = submit(client, {"spec": {**SMOKE, "map": "/etc/hosts"}})
    assert by_path.status_code == 422 and by_path.json()["detail"][0]["loc"] == ["body", "spec", "map"]


@pytest.mark.parametrize("path", ["/api/v1/maps", "/api/v1/experiments", "/api/v1/runs"])
def test_an_offset_past_any_database_integer_is_a_422(client, path):
    res = client.get(f"{path}?offset={2**63}", headers=SUBMIT)  # found by schemathesis: was a 500
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["query", "offset"]


@pytest.mark.parametrize("ref", ["%C2%B2", str(2**70)])
def test_a_map_reference_that_is_no_id_is_a_404(client, ref):
    res = client.get(f"/api/v1/maps/{ref}", headers=SUBMIT)  # found by schemathesis: "²" was a 500
    assert res.status_code == 404
