"""Finding 5 of the uploads review: one valid result broke the PostgreSQL leaderboard for
everyone. A lease holder completed with rmse 1e155; ``sum(rmse * rmse)`` overflowed float8
and ``GET /leaderboard`` answered 422 to every reader (SQLite: nulls), and no API call could
remove the run. The sums are now of rmse / max(rmse) (at most the count), and an admin may
delete a run."""

from __future__ import annotations

import math
import statistics

import pytest

from tests.service.helpers import ADMIN, SMOKE, SUBMIT, WORKER, claim, held, result_doc, submit


def complete_all(client, rmses: list[float]) -> list[int]:
    submit(client, {"spec": SMOKE, "sweep": {"seed": list(range(len(rmses)))}})
    runs = []
    for rmse in rmses:
        job = claim(client).json()
        res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                          json={"worker_id": "w1", "result": result_doc(job, {"rmse": rmse})})
        assert res.status_code == 204, res.text
        runs.append(job["run_id"])
    return runs


@pytest.mark.parametrize("rmses", [[1e155, 1.0], [1.7e308, 1.7e308, 1.0], [0.0, 0.0], [1e-300, 3e-300]])
def test_the_leaderboard_of_huge_or_tiny_rmses_is_finite_and_right(client, rmses):
    complete_all(client, rmses)
    res = client.get("/api/v1/leaderboard", headers=SUBMIT)
    assert res.status_code == 200, res.text
    [row] = res.json()
    assert row["runs"] == len(rmses) and row["best_rmse"] == min(rmses)
    scale = max(rmses) or 1.0
    assert row["rmse_mean"] == pytest.approx(statistics.fmean(r / scale for r in rmses) * scale, rel=1e-12)
    expected_std = statistics.stdev(r / scale for r in rmses) * scale
    assert math.isfinite(row["rmse_std"]) and row["rmse_std"] == pytest.approx(expected_std, rel=1e-9, abs=1e-320)


def test_an_admin_deletes_a_run_and_the_leaderboard_forgets_it(client):
    bad, good = complete_all(client, [1e155, 0.5])
    assert client.delete(f"/api/v1/runs/{bad}", headers=SUBMIT).status_code == 403
    assert client.delete(f"/api/v1/runs/{bad}", headers=WORKER).status_code == 403
    assert client.delete(f"/api/v1/runs/{bad}").status_code == 401
    assert client.delete(f"/api/v1/runs/{bad}", headers=ADMIN).status_code == 204
    assert client.get(f"/api/v1/runs/{bad}", headers=SUBMIT).status_code == 404
    assert client.delete(f"/api/v1/runs/{bad}", headers=ADMIN).status_code == 404
    [row] = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    assert (row["runs"], row["rmse_mean"], row["best_run_id"]) == (1, 0.5, good)


def test_a_deleted_runs_worker_loses_its_lease(client):
    submit(client, {"spec": SMOKE})
    job = claim(client).json()
    assert client.delete(f"/api/v1/runs/{job['run_id']}", headers=ADMIN).status_code == 204
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", json={"worker_id": "w1"}, headers=held(job))
    assert res.status_code == 409, res.text
