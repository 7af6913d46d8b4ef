"""The placement engine through the API: an optimized run's install sheet (CSV and PNG), its
placement report, and a later run that locks its beacons (``placement.locked_run``)."""

from __future__ import annotations

import csv
import io

import pytest
from PIL import Image

from beaconlib import clean, parse_spec, run_experiment
from tests.service.helpers import SUBMIT, claim, hand_in, submit

pytestmark = pytest.mark.slow  # real runs: scikit-learn's kNN asks the CPU count of a process (docs/testing.md)

ROOMS = {
    "name": "rooms",
    "width": 1.0,
    "height": 0.7,
    "walls": [[0.5, 0.0, 0.5, 0.3], [0.5, 0.4, 0.5, 0.7], [0.0, 0.35, 0.3, 0.35]],
    "sites": {"nx": 10, "ny": 7},
}
FAST = {
    "preset": "smoke",
    "map": "rooms",
    "channels": 3,
    "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.02}},
    "evaluation": {"failure_draws": 1},
}


def _run_claimed(client, plan) -> dict:
    """Claim the next job, run it for real, hand in result.json and complete it."""
    job = claim(client).json()
    result = clean(run_experiment(parse_spec(job["spec"]), plan=plan))
    hand_in(client, job, result)
    return result


@pytest.fixture
def optimized(client):
    from beaconlib import from_dict

    assert client.post("/api/v1/maps", json=ROOMS, headers=SUBMIT).status_code == 201
    plan = from_dict(ROOMS)
    spec = {**FAST, "placement": {"kind": "optimized", "count": 4, "front": [2, 4]}}
    run_id = submit(client, {"spec": spec}).json()["runs"][0]["id"]
    return run_id, _run_claimed(client, plan), plan


def test_an_optimized_runs_install_sheet_lists_every_beacon_to_mount(client, optimized):
    run_id, result, _plan = optimized
    response = client.get(f"/api/v1/runs/{run_id}/install-sheet", headers=SUBMIT)
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    assert "attachment" in response.headers["content-disposition"]
    lines = response.text.splitlines()
    assert lines[0].startswith("# beacon install sheet") and "map units" in lines[0]
    rows = list(csv.DictReader(lines[1:]))
    beacons = result["placement"]["beacons"]
    assert [int(r["number"]) for r in rows] == list(range(1, len(beacons) + 1)) and len(rows) == 4
    for row, b in zip(rows, beacons, strict=True):
        assert float(row["x"]) == pytest.approx(b["x"], abs=1e-4) and int(row["channel"]) == b["channel"]
        assert row["status"] == "new" and float(row["gain"]) > 0
    picture = client.get(f"/api/v1/runs/{run_id}/install-sheet?format=png", headers=SUBMIT)
    assert picture.status_code == 200 and picture.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(picture.content)).size[0] > 300


def test_the_placement_report_has_the_front_and_each_failure(client, optimized):
    run_id, result, _plan = optimized
    report = client.get(f"/api/v1/runs/{run_id}/placement-report", headers=SUBMIT).json()
    assert report["design"]["objective"] == "a-optimal" and report["design"]["scored"]["beacons"] == [2, 4]
    assert len(report["failures"]["rmse"]) == len(report["failures"]["bound"]) == 4
    m = report["metrics"]
    assert 0 < m["crlb_bound"] < m["chance_rmse"] and m["failure_worst_bound"] > m["crlb_bound"]
    assert m["failure_worst_rmse"] >= m["failure_mean_rmse"]


def test_a_later_run_locks_the_placement_of_an_earlier_one(client, optimized):
    run_id, result, plan = optimized
    spec = {**FAST, "placement": {"kind": "optimized", "count": 2, "locked_run": run_id}}
    second = submit(client, {"spec": spec})
    assert second.status_code == 201, second.text
    stored = client.get(f"/api/v1/runs/{second.json()['runs'][0]['id']}", headers=SUBMIT).json()["spec"]
    assert stored["placement"]["locked"] == result["placement"]["beacons"]  # the beacons, not a reference
    done = _run_claimed(client, plan)
    assert done["placement"]["beacons"][:4] == result["placement"]["beacons"] and done["design"]["locked"] == 4
    assert len(done["placement"]["beacons"]) == 6


@pytest.mark.parametrize("locked_run,channels,message", [(999, 3, "no run 999"), (None, 4, "channels")])
def test_locking_a_run_that_is_not_there_or_differs_is_a_422_at_the_field(client, optimized, locked_run, channels,
                                                                         message):
    run_id, _result, _plan = optimized
    spec = {**FAST, "channels": channels, "placement": {"kind": "optimized", "count": 2,
                                                        "locked_run": locked_run or run_id}}
    response = submit(client, {"spec": spec})
    assert response.status_code == 422
    detail = response.json()["detail"][0]
    assert detail["loc"][-2:] == ["placement", "locked_run"] and message in detail["msg"]
