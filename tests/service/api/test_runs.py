from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from beaconlib import clean, parse_spec, read_survey, run_experiment, write_survey
from service.render import INK
from tests.beaconlib.survey.conftest import HEIGHT, WIDTH, synthetic_plan, synthetic_survey
from tests.service.helpers import (
    ADMIN,
    SMOKE,
    SUBMIT,
    claim,
    hand_in,
    held,
    result_doc,
    sign_in_form,
    submit,
)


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
    rows = {r["method"]: r for r in board}
    assert set(rows) == {"learned/learned", "nbp:beacon9/knn"}
    learned = rows["learned/learned"]
    assert (learned["runs"], learned["seeds"], learned["best_rmse"]) == (3, 3, 0.1)
    assert learned["rmse_mean"] == pytest.approx(0.2) and learned["rmse_std"] == pytest.approx(0.1)
    assert learned["training_preset"] == "smoke" and learned["protocol"] == "grid 0.05+0.025, 4 draws, block 2"
    assert learned["best_run_id"] == exp["runs"][1]["id"]
    assert (rows["nbp:beacon9/knn"]["runs"], rows["nbp:beacon9/knn"]["rmse_std"]) == (1, None)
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


@pytest.mark.parametrize("path", ["/api/v1/maps", "/api/v1/experiments", "/api/v1/runs"])
def test_an_offset_past_any_database_integer_is_a_422(client, path):
    res = client.get(f"{path}?offset={2**63}", headers=SUBMIT)  # found by schemathesis: was a 500
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["query", "offset"]


def test_the_leaderboard_never_mixes_presets_or_protocols(client):
    """Runs of another evaluation protocol or training preset are their own rows, each with
    its own mean, seeds and best run."""
    specs = [SMOKE, {**SMOKE, "evaluation": {"draws": 2}}, {**SMOKE, "training": {"preset": "quick", "iterations": 10}}]
    for spec in specs:
        submit(client, {"spec": spec, "sweep": {"seed": [0, 1]}})
    rmse = iter([0.1, 0.3, 0.2, 0.4, 0.5, 0.7])
    while (res := claim(client)).status_code == 200:
        job = res.json()
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                    json={"worker_id": "w1", "result": result_doc(job, {"rmse": next(rmse)})})
    board = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    got = sorted((r["training_preset"], r["protocol"], r["runs"], r["seeds"], round(r["rmse_mean"], 6)) for r in board)
    assert got == [("quick", "grid 0.05+0.025, 4 draws, block 2", 2, 2, 0.6),  # the top-level smoke sets it
                   ("smoke", "grid 0.05+0.025, 2 draws, block 2", 2, 2, 0.3),
                   ("smoke", "grid 0.05+0.025, 4 draws, block 2", 2, 2, 0.2)]


def test_a_leaderboard_row_holds_one_configuration_and_says_what_it_sets(client):
    """Runs that differ only in an override (``training.iterations``) were one row, their
    RMSEs averaged; now each configuration is its own row (the seeds of one configuration
    still together), and the row names the setting that sets it apart."""
    submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1]}})
    submit(client, {"spec": {**SMOKE, "training": {"iterations": 150}}, "sweep": {"seed": [0, 1]}})
    rmse = iter([0.1, 0.2, 0.5, 0.7])
    while (res := claim(client)).status_code == 200:
        job = res.json()
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                    json={"worker_id": "w1", "result": result_doc(job, {"rmse": next(rmse)})})
    board = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    got = sorted((r["runs"], r["seeds"], round(r["rmse_mean"], 6), r["settings"].get("training.iterations"))
                 for r in board)
    assert got == [(2, 2, 0.15, None), (2, 2, 0.6, 150)]
    assert len({r["config_key"] for r in board}) == 2
    assert all(r["chance_rmse"] is None for r in board)  # these results carry no chance reference
    assert sign_in_form(client, follow_redirects=False).status_code == 303
    assert "training.iterations=150" in client.get("/ui/leaderboard").text


def test_the_kept_leaderboard_follows_every_success_and_deletion(client):
    """The API and the page keep the grouped rows until the set of succeeded jobs changes
    (service.leaderboard.LeaderboardCache): each success and each deleted run is seen at once."""
    submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1, 2]}})
    seen, done = [], []
    while (res := claim(client)).status_code == 200:
        job = res.json()
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                    json={"worker_id": "w1", "result": result_doc(job, {"rmse": 0.1 * (len(done) + 1)})})
        done.append(job["run_id"])
        (row,) = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
        seen.append((row["runs"], round(row["rmse_mean"], 9)))
        assert client.get("/api/v1/leaderboard", headers=SUBMIT).json() == [row]  # the kept rows: the same
    assert seen == [(1, 0.1), (2, 0.15), (3, 0.2)]
    assert client.delete(f"/api/v1/runs/{done[-1]}", headers=ADMIN).status_code == 204
    (row,) = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    assert (row["runs"], round(row["rmse_mean"], 9)) == (2, 0.15)


def test_a_deletion_and_a_completion_that_keep_the_count_and_id_sum_still_move_the_leaderboard(client):
    """Two succeeded runs deleted and two others completed, so that the succeeded jobs'
    count and id sum are what they were (the cache's old version): the deleted best run is
    gone from the row at once."""
    submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1, 2, 3]}})
    jobs = [claim(client).json() for _ in range(4)]
    first, second, third, fourth = jobs

    def complete(job, rmse):
        done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                           json={"worker_id": "w1", "result": result_doc(job, {"rmse": rmse})})
        assert done.status_code == 204, done.text

    complete(first, 0.1)
    complete(fourth, 0.4)
    (row,) = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    assert (row["best_run_id"], round(row["rmse_mean"], 9)) == (first["run_id"], 0.25)
    for job in (first, fourth):
        assert client.delete(f"/api/v1/runs/{job['run_id']}", headers=ADMIN).status_code == 204
    complete(second, 0.3)
    complete(third, 0.5)
    assert second["job_id"] + third["job_id"] == first["job_id"] + fourth["job_id"]  # the same count and sum
    (row,) = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    assert (row["best_run_id"], row["runs"], round(row["rmse_mean"], 9)) == (second["run_id"], 2, 0.4)
    page = client.get("/ui/leaderboard", headers=SUBMIT)
    assert f"/ui/runs/{first['run_id']}" not in page.text


def test_a_deleted_runs_id_is_never_given_to_another_run(client):
    """The last run deleted, the next one submitted takes a new id (SQLite reused it before
    migration 0008), and so do its experiment and job: a saved link never shows another run."""
    first = submit(client, {"spec": SMOKE}).json()
    (run,) = first["runs"]
    job = claim(client).json()
    assert client.delete(f"/api/v1/runs/{run['id']}", headers=ADMIN).status_code == 204
    assert client.get(f"/api/v1/runs/{run['id']}", headers=SUBMIT).status_code == 404
    second = submit(client, {"spec": {**SMOKE, "seed": 5}}).json()
    assert second["runs"][0]["id"] > run["id"] and second["id"] > first["id"]
    assert claim(client).json()["job_id"] > job["job_id"]
    assert client.get(f"/api/v1/runs/{run['id']}", headers=SUBMIT).status_code == 404


def test_equal_rmses_have_a_std_of_zero_on_postgresql(client):
    """PostgreSQL sums the leaderboard's RMSEs exactly (numeric): float sums cancel in
    squares - total^2 / n and gave a std of about 7e-9 for equal RMSEs. SQLite has no exact
    type: there the std is zero to round-off."""
    submit(client, {"spec": SMOKE, "sweep": {"seed": list(range(7))}})
    while (res := claim(client)).status_code == 200:
        job = res.json()
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                    json={"worker_id": "w1", "result": result_doc(job, {"rmse": 0.1234567})})
    (row,) = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
    assert row["runs"] == 7 and row["rmse_mean"] == pytest.approx(0.1234567, rel=1e-15)
    if client.app.state.db.engine.dialect.name == "postgresql":
        assert row["rmse_std"] == 0.0
    else:
        assert row["rmse_std"] == pytest.approx(0.0, abs=1e-7)


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_a_survey_runs_png_has_its_test_points_coloured_by_error_and_its_transmitters(client, tmp_path):
    plan = synthetic_plan()
    body = {"name": "floor", "width": WIDTH, "height": HEIGHT, "walls": plan.walls.tolist(),
            "sites": plan.sites.tolist()}
    assert client.post("/api/v1/maps", json=body, headers=SUBMIT).status_code == 201
    write_survey(synthetic_survey(0, points=80, plan=plan), tmp_path / "p.csv", tmp_path / "t.csv")
    files = {"points": ("points.csv", (tmp_path / "p.csv").read_bytes()),
             "transmitters": ("transmitters.csv", (tmp_path / "t.csv").read_bytes())}
    dataset = client.post("/api/v1/datasets", params={"name": "floor-survey"}, files=files, headers=SUBMIT).json()
    spec = {"kind": "survey", "map": "floor", "survey": {
        "dataset": dataset["id"], "methods": ["knn"], "split": {"by": "group", "train": ["day1"], "test": ["day2"]}}}
    run_id = submit(client, {"spec": spec}).json()["runs"][0]["id"]
    job = claim(client).json()
    # the worker's run of the claimed spec, on the survey it would download
    result = clean(run_experiment(parse_spec(job["spec"]), plan=plan,
                                  survey=read_survey(tmp_path / "p.csv", tmp_path / "t.csv")))
    hand_in(client, job, result)
    response = client.get(f"/api/v1/runs/{run_id}/error-map?format=png", headers=SUBMIT)
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    pixels = np.asarray(Image.open(io.BytesIO(response.content)).convert("RGB")).astype(int)
    ink = (pixels == INK).all(-1).sum()
    assert ink > 6 * 60  # six filled transmitter squares (9 x 9) besides the text and frames
    coloured = {tuple(p) for p in pixels.reshape(-1, 3) if p.max() - p.min() > 60}
    assert len(coloured) > 20  # test points in many colours of the ramp, not one
    (tmp_path / "survey.png").write_bytes(response.content)
    assert client.get(f"/api/v1/runs/{run_id}/error-map", headers=SUBMIT).json()["metric"] == "mean_error"
