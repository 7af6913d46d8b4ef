from __future__ import annotations

import hashlib

from beaconlib import protocol
from tests.service.helpers import SMOKE, SUBMIT, WORKER, claim, held, result_doc, submit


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
    # the result travels once: the completion's document is kept as the run's result.json,
    # byte for byte the worker's own copy of it
    assert [a["name"] for a in arts] == ["recording.rrd", "result.json"]
    kept = client.get(f"/api/v1/runs/{run_id}/artifacts/result.json", headers=SUBMIT)
    assert kept.content == protocol.result_file_bytes(result) and kept.headers["content-type"] == "application/json"
    dl = client.get(f"/api/v1/runs/{run_id}/artifacts/recording.rrd", headers=SUBMIT)
    assert dl.content == payload
    assert client.get(f"/api/v1/runs/{run_id}/artifacts/..%2F..%2Fetc%2Fpasswd", headers=SUBMIT).status_code in (
        404,
        422,
    )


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


def test_capabilities_route_cuda_jobs(client):
    submit(client, {"spec": {**SMOKE, "training": {"device": "cuda"}}})
    assert claim(client, caps=[]).status_code == 204
    assert claim(client, caps=["cuda"]).status_code == 200


def group_claim(client, max_jobs, worker="w1"):
    return client.post("/api/v1/worker/claim", json={"worker_id": worker, "capabilities": [], "max_jobs": max_jobs},
                       headers=WORKER)


def beat(client, job):
    return client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job), json={"worker_id": "w1"})


def test_a_group_claim_hands_out_the_compatible_jobs_of_one_sweep_each_with_its_own_lease(client):
    seeds = submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1, 2], "training.lr": [0.01]}}).json()
    other_sweep = submit(client, {"spec": SMOKE, "sweep": {"seed": [5, 6]}}).json()
    lengths = submit(client, {"spec": SMOKE, "sweep": {"training.iterations": [100, 200]}}).json()
    first = group_claim(client, 8).json()
    members = [first, *first["group"]]
    assert sorted(m["run_id"] for m in members) == sorted(r["id"] for r in seeds["runs"])
    assert len({m["lease_token"] for m in members}) == 3 and all(m["attempt"] == 1 for m in members)
    assert all("group" not in m for m in first["group"])
    for m in members:  # each lease is its own: its token holds its job and no other
        assert beat(client, m).status_code == 200
    assert beat(client, {**members[1], "lease_token": members[2]["lease_token"]}).status_code == 409
    # a cancel reaches one member; the others go on
    client.post(f"/api/v1/runs/{members[1]['run_id']}/cancel", headers=SUBMIT)
    assert [beat(client, m).json()["cancel_requested"] for m in members] == [False, True, False]
    # another sweep with the same set-up is another group; a different iteration count is too
    second = group_claim(client, 8).json()
    assert sorted([second["run_id"], *(m["run_id"] for m in second["group"])]) == \
        sorted(r["id"] for r in other_sweep["runs"])
    third, fourth = group_claim(client, 8).json(), group_claim(client, 8).json()
    assert third["group"] == [] and fourth["group"] == []
    assert {third["run_id"], fourth["run_id"]} == {r["id"] for r in lengths["runs"]}
    assert group_claim(client, 8).status_code == 204


def test_a_group_claim_takes_no_more_than_asked_and_baselines_one_at_a_time(client):
    submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1, 2, 3, 4]}})
    knn = {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon9"}, "inference": {"kind": "knn"}}
    submit(client, {"spec": knn, "sweep": {"seed": [0, 1]}})
    sizes = [1 + len(group_claim(client, 2).json()["group"]) for _ in range(3)]
    assert sizes == [2, 2, 1]
    assert group_claim(client, 8).json()["group"] == [] and group_claim(client, 8).json()["group"] == []
    assert claim(client).status_code == 204


def test_max_jobs_out_of_range_is_a_field_error(client):
    for bad in (0, 65, "2", 1.5):
        r = group_claim(client, bad)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "max_jobs"], bad


def test_the_worker_routes_are_declared_once_and_the_service_mounts_each():
    """Every ``*_ROUTE`` of the protocol is a route of the service under ``WORKER_BASE``, and
    the service has no worker route the protocol does not declare (the client's paths are
    ``protocol.worker_path`` of them)."""
    from beaconlib import protocol
    from service.app import create_app
    from service.settings import Settings

    declared = {protocol.WORKER_BASE + getattr(protocol, n) for n in dir(protocol) if n.endswith("_ROUTE")}
    app = create_app(Settings(database_url="sqlite://", tokens={}), migrate=False)
    mounted = {path for path in app.openapi()["paths"] if path.startswith(protocol.WORKER_BASE)}
    assert declared == mounted
    assert protocol.worker_path(protocol.ARTIFACT_ROUTE, job_id="7", name="result.json") == \
        "/api/v1/worker/jobs/7/artifacts/result.json"
