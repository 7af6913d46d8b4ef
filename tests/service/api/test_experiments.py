from __future__ import annotations

from tests.service.helpers import SMOKE, SUBMIT, submit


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


def test_service_refuses_local_file_paths_in_specs(client):
    spec = {"kind": "network-localization", "network": {"signal_csv": "/etc/passwd", "base_positions_csv": "/x"}}
    res = submit(client, {"spec": spec})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"][-1] == "signal_csv"
    by_path = submit(client, {"spec": {**SMOKE, "map": "/etc/hosts"}})
    assert by_path.status_code == 422 and by_path.json()["detail"][0]["loc"] == ["body", "spec", "map"]
