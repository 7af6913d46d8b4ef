"""Findings 5 and 6: hostile input gets a 4xx naming the field, never a 500, and nothing
is silently changed (NaN stored as null) or accepted only to fail on a worker later."""

from __future__ import annotations

import pytest

from service.render import error_map_png, layout
from tests.security.helpers import SMOKE, claim, held, result_doc, submit
from tests.service.helpers import ADMIN, SUBMIT, WORKER


def post_raw(client, path, text, headers=SUBMIT):
    return client.post(path, content=text.encode(), headers={**headers, "Content-Type": "application/json"})


@pytest.mark.parametrize("number", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_non_finite_numbers_are_a_422_with_their_path(client, number):
    spec = f'{{"spec": {{"preset": "smoke", "propagation": {{"p0": {number}}}}}}}'
    res = post_raw(client, "/api/v1/experiments", spec)
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"] == ["body", "spec", "propagation", "p0"]
    res = post_raw(client, "/api/v1/experiments", f'{{"spec": {{"preset": "smoke"}}, "priority": {number}}}')
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "priority"]
    res = post_raw(client, "/api/v1/worker/claim", f'{{"worker_id": "w", "capabilities": [{number}]}}', WORKER)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "capabilities", 0]
    assert client.get("/api/v1/runs", headers=SUBMIT).json()["total"] == 0  # nothing stored, nothing nulled


def test_heartbeat_progress_nan_is_a_422(client):
    submit(client)
    job = claim(client)
    res = post_raw(client, f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", '{"progress": NaN}', held(job))
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "progress"]


def test_json_nested_deeper_than_64_is_a_422(client):
    deep = '{"a": ' * 900 + "1" + "}" * 900
    for body in (f'{{"spec": {deep}}}', f'{{"spec": {{"preset": "smoke"}}, "sweep": {{"name": [{deep}]}}}}'):
        res = post_raw(client, "/api/v1/experiments", body)
        assert res.status_code == 422 and "nested deeper" in res.json()["detail"][0]["msg"]
    res = post_raw(client, "/api/v1/experiments", "[" * 100_000 + "]" * 100_000)
    assert res.status_code == 422


def test_a_validation_error_always_renders(client):
    # pydantic echoes inputs; an echo that is not JSON (here a bytes-like path) still renders
    res = client.get("/api/v1/runs?channels=nan", headers=SUBMIT)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["query", "channels"]


BAD_RESULTS = [
    ({"metrics": {"rmse": -1.0}}, ["metrics", "rmse"]),
    ({"metrics": {"rmse": 0.1, "num_beacons": 2**70}}, ["metrics", "num_beacons"]),
    ({"metrics": {"rmse": 0.1, "num_beacons": 2**40}}, ["metrics", "num_beacons"]),
    ({"metrics": "fast"}, ["metrics"]),
    ({"history": {"iteration": ["10", "20"], "mse": [1.0, 0.5]}}, ["history", "iteration"]),
    ({"history": {"iteration": [1e30], "mse": [1.0]}}, ["history", "iteration"]),
    ({"history": {"iteration": [-10, 0], "mse": [1.0, 0.5]}}, ["history", "iteration"]),
    ({"history": {"iteration": [20, 10], "mse": [1.0, 0.5]}}, ["history", "iteration"]),
    ({"history": {"iteration": [10, 20], "mse": [1.0]}}, ["history"]),
    ({"history": "long"}, ["history"]),
    ({"error_map": {"x": [0.5], "y": [0.5], "values": "hot", "metric": "rmse"}}, ["error_map", "values"]),
    ({"error_map": {"x": [0.5, 0.6], "y": [0.5], "values": [[1.0]], "metric": "rmse"}}, ["error_map"]),
    ({"placement": {"channels": 8, "beacons": [{"x": "left", "y": 0.1, "channel": 0}]}}, ["placement", "beacons"]),
    ({"placement": {"channels": 2, "beacons": [{"x": 0.1, "y": 0.1, "channel": 7}]}}, ["placement"]),
]


@pytest.mark.parametrize("bad,loc", BAD_RESULTS, ids=[str(i) for i in range(len(BAD_RESULTS))])
def test_a_forged_or_malformed_result_is_refused_and_the_job_stays_running(client, bad, loc):
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client)
    doc = result_doc(job, {"rmse": 0.1})
    doc.update(bad)
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", json={"result": doc}, headers=held(job))
    assert res.status_code == 422, res.text
    got = res.json()["detail"][0]["loc"]
    assert got[:2] == ["body", "result"] and got[2:2 + len(loc)] == loc, got
    run = client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()
    assert run["state"] == "running" and run["rmse"] is None
    assert client.get(f"/api/v1/runs/{run_id}/error-map?format=png", headers=SUBMIT).status_code == 404


def test_negative_metric_iterations_are_refused(client):
    submit(client)
    job = claim(client)
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job),
                      json={"metrics": [{"name": "mse", "iteration": -1, "value": 1.0}]})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"][:3] == ["body", "metrics", 0]


def test_the_png_of_an_extreme_map_is_small():
    from io import BytesIO

    from PIL import Image

    # such maps are legal to store; no run can measure them any more (no evaluation point
    # fits), but the picture of a stored error map is bounded whatever the aspect ratio
    for width, height in ((1e-300, 1e6), (0.001, 1.0), (1e6, 1e-300)):
        png = error_map_png({"values": [[0.1, 0.2]]}, width, height, [[0, 0, width, height]],
                            {"beacons": [{"x": width / 2, "y": height / 2, "channel": 0}]})
        w, h = Image.open(BytesIO(png)).size
        assert max(w, h) == 800 and min(w, h) >= 1


def test_the_png_of_a_long_thin_map_is_drawn_once_and_small(client, monkeypatch):
    from io import BytesIO

    from PIL import Image

    from service import sheets

    drawn = []
    monkeypatch.setattr(sheets, "error_map_png", lambda *a, **k: drawn.append(1) or error_map_png(*a, **k))

    width, height = 0.2, 20.0
    made = client.post("/api/v1/maps", json={"name": "corridor", "width": width, "height": height, "walls": [],
                                             "sites": {"nx": 2, "ny": 40}}, headers=SUBMIT)
    assert made.status_code == 201, made.text
    run_id = submit(client, {**SMOKE, "map": "corridor", "placement": {"kind": "fixed", "layout": "grid", "count": 4},
                             "inference": {"kind": "knn"}})["runs"][0]["id"]
    job = claim(client)
    doc = result_doc(job, {"rmse": 0.1}, error_map={"x": [0.1], "y": [5.0, 15.0], "values": [[0.1], [0.2]],
                                                    "metric": "rmse"})
    assert client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", json={"result": doc},
                       headers=held(job)).status_code == 204
    first = client.get(f"/api/v1/runs/{run_id}/error-map?format=png", headers=SUBMIT)
    # the map 8 x 754 pixels, the colour bar, legend and scale bar beside and under it: 800 tall
    assert first.status_code == 200 and Image.open(BytesIO(first.content)).size == layout(width, height).size
    assert layout(width, height).size[1] == 800 and layout(width, height).map == (8, 8, 16, 762)
    # rendered once: the second answer is the cached picture
    assert client.get(f"/api/v1/runs/{run_id}/error-map?format=png", headers=SUBMIT).content == first.content
    assert len(drawn) == 1


NUL = "%00"


def test_nul_bytes_in_any_text_are_a_422_on_every_endpoint(client):
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client)
    cases = [
        ("post", "/api/v1/experiments", {"json": {"spec": {**SMOKE, "name": "a\x00b"}}}, ["body", "spec", "name"]),
        ("get", f"/api/v1/runs?kind=a{NUL}", {}, ["query", "kind"]),
        ("get", f"/api/v1/runs?map=a{NUL}", {}, ["query", "map"]),
        ("get", f"/api/v1/maps/a{NUL}b", {}, ["path"]),
        ("post", "/api/v1/experiments", {"json": {"spec": {**SMOKE, "map": "m\x00"}}}, ["body", "spec", "map"]),
        ("get", f"/api/v1/leaderboard?propagation=x{NUL}", {}, ["query", "propagation"]),
        ("get", f"/api/v1/runs/{run_id}/history?name=x{NUL}", {}, ["query", "name"]),
        ("post", "/api/v1/worker/claim", {"json": {"worker_id": "w\x00"}, "headers": WORKER}, ["body", "worker_id"]),
        ("post", f"/api/v1/worker/jobs/{job['job_id']}/heartbeat",
         {"json": {"metrics": [{"name": "m\x00", "iteration": 1, "value": 1.0}]}, "headers": held(job)},
         ["body", "metrics", 0, "name"]),
        ("post", f"/api/v1/worker/jobs/{job['job_id']}/fail",
         {"json": {"error": "e\x00", "retryable": True}, "headers": held(job)}, ["body", "error"]),
        ("post", "/api/v1/maps", {"json": {"name": "m", "width": 1, "height": 1, "walls": [], "sites": {"nx\x00": 1}}},
         ["body", "sites", "nx\x00"]),
    ]
    for method, path, kwargs, loc in cases:
        kwargs.setdefault("headers", SUBMIT)
        res = getattr(client, method)(path, **kwargs)
        assert res.status_code == 422, (path, res.status_code, res.text)
        assert res.json()["detail"][0]["loc"] == loc, (path, res.json())
    assert client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "running"


@pytest.mark.parametrize("body, loc", [
    ({"error": "e", "retryable": "yes"}, ["body", "retryable"]),
    ({"error": "e", "retryable": 1}, ["body", "retryable"]),
    ({"error": "e", "retryable": "false"}, ["body", "retryable"]),
    ({"error": "e", "retryable": None}, ["body", "retryable"]),
    ({"error": 7}, ["body", "error"]),
    ({"error": "e", "worker_id": 7}, ["body", "worker_id"]),
])
def test_worker_bodies_take_strict_types_and_a_refusal_changes_nothing(client, body, loc):
    """Issue #25: ``retryable: "yes"`` was read as true. Every worker body field takes its own
    JSON type only; the refusal names the field and the job is still held."""
    run_id = submit(client)["runs"][0]["id"]
    job = claim(client)
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", json=body, headers=held(job))
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"] == loc, res.json()
    beat = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", json={"progress": True},
                       headers=held(job))
    assert beat.status_code == 422 and beat.json()["detail"][0]["loc"] == ["body", "progress"]
    assert client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "running"
    ok = client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", json={"error": "e", "retryable": False},
                     headers=held(job))
    assert ok.status_code == 204 and client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "failed"


def test_a_long_layout_name_is_a_422_not_a_database_error(client):
    res = client.post("/api/v1/experiments", headers=SUBMIT, json={"spec": {
        **SMOKE, "placement": {"kind": "fixed", "layout": "nbp:" + "x" * 300}, "inference": {"kind": "knn"}}})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"][:4] == ["body", "spec", "placement", "layout"]


@pytest.mark.parametrize("placement,inference,loc", [
    ({"kind": "fixed", "layout": "nbp:../../etc/passwd"}, {"kind": "knn"}, ["placement", "layout"]),
    ({"kind": "fixed", "layout": "nbp:beacon9"}, {"kind": "knn", "knn": {"fingerprint_step": 0.0006,
                                                                           "fingerprint_draws": 100}},
     ["inference", "knn"]),
])
def test_specs_only_a_worker_would_refuse_are_refused_at_submit(client, placement, inference, loc):
    res = client.post("/api/v1/experiments", headers=SUBMIT,
                      json={"spec": {**SMOKE, "placement": placement, "inference": inference}})
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"][2:2 + len(loc)] == loc, res.json()
    assert client.get("/api/v1/runs", headers=SUBMIT).json()["total"] == 0


def test_an_upload_needs_its_checksum(client):
    submit(client)
    job = claim(client)
    res = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/result.json", content=b"{}", headers=held(job))
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["header", "X-Checksum-Sha256"]


def test_an_unwritable_store_is_a_503_naming_it(client, tmp_path):
    import hashlib

    submit(client)
    job = claim(client)
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("")  # even root cannot create files under a regular file
    client.app.state.store.root = blocked
    res = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/result.json", content=b"{}",
                     headers=held(job, **{"X-Checksum-Sha256": hashlib.sha256(b"{}").hexdigest()}))
    assert res.status_code == 503 and "artifact store" in res.json()["detail"]
    assert client.get(f"/api/v1/runs/{job['run_id']}/artifacts", headers=ADMIN).json() == []


@pytest.mark.parametrize("body,path,loc", [
    ('"\\ud800"', "/api/v1/experiments", ["body"]),
    ('{"spec": {"preset": "smoke"}, "\\ud800": 1}', "/api/v1/experiments", ["body", "\\ud800"]),
    ('{"spec": {"preset": "smoke"}, "priority": "\\ud800"}', "/api/v1/experiments", ["body", "priority"]),
    ('{"spec": {"preset": "smoke", "name": "a\\udc80"}}', "/api/v1/experiments", ["body", "spec", "name"]),
    ('{"worker_id": "\\ud800"}', "/api/v1/worker/claim", ["body", "worker_id"]),
    ('{"worker_id": "w", "capabilities": ["\\ud800"]}', "/api/v1/worker/claim", ["body", "capabilities", 0]),
])
def test_a_lone_surrogate_is_a_422_that_renders(client, body, path, loc):
    # found by review: the 422 echoing it could not be encoded (a 500); stored, it came back changed
    res = post_raw(client, path, body, WORKER if "worker" in path else SUBMIT)
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"] == loc


@pytest.mark.parametrize("value", ['"NaN"', '"-inf"', '"1e400"', '"Infinity"'])
def test_non_finite_numbers_as_strings_are_refused_too(client, value):
    submit(client)
    job = claim(client)
    res = post_raw(client, f"/api/v1/worker/jobs/{job['job_id']}/heartbeat",
                   f'{{"metrics": [{{"name": "loss", "iteration": 1, "value": {value}}}], "progress": 0.5}}',
                   held(job))
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "metrics", 0, "value"]
    res = post_raw(client, f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", f'{{"progress": {value}}}', held(job))
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "progress"]


def test_a_map_reference_of_5000_digits_is_a_404(client):
    assert client.get("/api/v1/maps/" + "1" * 5000, headers=SUBMIT).status_code in (404, 422)
    assert client.delete("/api/v1/maps/" + "1" * 150, headers=SUBMIT).status_code == 404


def test_a_map_name_cannot_pass_for_an_id(client):
    body = {"width": 1.0, "height": 1.0, "walls": [], "sites": {"nx": 2, "ny": 2}}
    res = client.post("/api/v1/maps", json={"name": "6", **body}, headers=SUBMIT)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "name"]
    up = client.post("/api/v1/maps/upload?name=7", files={"file": ("m.txt", "1000 700\n5 5\n")}, headers=SUBMIT)
    assert up.status_code == 422 and up.json()["detail"][0]["loc"] == ["query", "name"]
    for i in range(3):
        assert client.post("/api/v1/maps", json={"name": f"room{i}", **body}, headers=SUBMIT).status_code == 201
    assert client.get("/api/v1/maps/6", headers=SUBMIT).json()["name"] == "room2"  # digits are an id


def test_a_small_sweep_of_a_large_spec_is_refused_before_it_is_copied(client):
    beacons = [{"x": 0.1 + (i % 90) * 0.01, "y": 0.1 + (i // 90) * 0.001, "channel": 0} for i in range(10_000)]
    spec = {**SMOKE, "placement": {"kind": "fixed", "beacons": beacons}, "inference": {"kind": "knn"}}
    res = client.post("/api/v1/experiments", json={"spec": spec, "sweep": {"seed": list(range(100))}}, headers=SUBMIT)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "sweep"], res.text[:300]
    assert client.get("/api/v1/runs", headers=SUBMIT).json()["total"] == 0


def test_a_series_name_the_database_cannot_hold_is_refused_on_both_databases(client):
    submit(client)
    job = claim(client)
    doc = result_doc(job, {"rmse": 0.1}, history={"iteration": [1], "x" * 150: [1.0]})
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", json={"result": doc}, headers=held(job))
    assert res.status_code == 422 and res.json()["detail"][0]["loc"][:3] == ["body", "result", "history"]


def test_large_sweep_values_count_toward_the_stored_size(client):
    import random

    rng = random.Random(0)

    def beacons(n):
        return [{"x": rng.uniform(0.1, 0.9), "y": rng.uniform(0.05, 0.65), "channel": rng.randrange(8)}
                for _ in range(n)]

    spec = {**SMOKE, "placement": {"kind": "fixed", "layout": "grid"}}  # tiny: the values are the bulk
    res = client.post("/api/v1/experiments", headers=SUBMIT, json={
        "spec": spec, "sweep": {"placement.beacons": [beacons(5000), beacons(5000)], "seed": list(range(50))}})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "sweep"], res.text[:300]
    assert client.get("/api/v1/runs", headers=SUBMIT).json()["total"] == 0


@pytest.mark.parametrize("point,loc", [
    ({"name": "loss", "iteration": 1, "value": True}, "value"),
    ({"name": "loss", "iteration": 1, "value": "3.5"}, "value"),
    ({"name": "loss", "iteration": "2", "value": 1.0}, "iteration"),
    ({"name": "loss", "iteration": 3.0, "value": 1.0}, "iteration"),
])
def test_metric_points_are_numbers_not_coerced_strings_or_booleans(client, point, loc):
    submit(client)
    job = claim(client)
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job), json={"metrics": [point]})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "metrics", 0, loc]
