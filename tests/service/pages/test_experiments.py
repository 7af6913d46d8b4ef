"""What sets like apart from unlike on the pages: the experiments list's configuration
columns, best RMSE against chance and a progress bar by outcome; compare's spec differences
first and each run against chance."""

from __future__ import annotations

import re

from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, SUBMIT, claim, held, result_doc, sign_in_form, submit


def _complete(client, job, rmse, chance=0.35):
    done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                       json={"worker_id": "w1", "result": result_doc(job, {"rmse": rmse, "chance_rmse": chance})})
    assert done.status_code == 204, done.text


def test_the_experiments_list_says_what_sets_each_apart_and_how_far_from_chance(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        swept = submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1]}}).json()
        short = submit(client, {"spec": {**SMOKE, "training": {"iterations": 150}}}).json()
        cancelled = submit(client, {"spec": {**SMOKE, "seed": 9}, "sweep": {"channels": [2, 4]}}).json()
        first, second = claim(client).json(), claim(client).json()
        _complete(client, first, 0.05)
        _complete(client, second, 0.30)  # the swept experiment's worse seed
        _complete(client, claim(client).json(), 0.30)  # the short one: near chance (0.30 > 0.5 x 0.35)
        assert client.post(f"/api/v1/experiments/{cancelled['id']}/cancel", headers=SUBMIT).status_code == 200
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        html = client.get("/ui/experiments").text
        rows = {int(m.group(1)): m.group(2) for m in re.finditer(r'<tr data-experiment="(\d+)">(.*?)</tr>', html, re.S)}
        assert "sweeps seed" in rows[swept["id"]] and "14 % of chance" in rows[swept["id"]]
        assert "near chance" not in rows[swept["id"]]
        assert "training.iterations=150" in rows[short["id"]] and "near chance" in rows[short["id"]]
        assert "training.iterations" not in rows[swept["id"]] and "smoke" in rows[swept["id"]]
        # a cancelled experiment's bar is grey (cancelled), never a full green one
        assert 'class="cancelled" style="width: 100.0%"' in rows[cancelled["id"]]
        assert 'class="succeeded"' not in rows[cancelled["id"]]
        assert 'class="succeeded" style="width: 100.0%"' in rows[swept["id"]]


def test_compare_shows_what_differs_between_the_specs_first(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        a = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
        b = submit(client, {"spec": {**SMOKE, "seed": 4, "training": {"iterations": 150}}}).json()["runs"][0]["id"]
        _complete(client, claim(client).json(), 0.05)
        _complete(client, claim(client).json(), 0.30)
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        html = client.get(f"/ui/compare?run={a}&run={b}").text
        differences = html[html.index('id="compare-differences"'):html.index('id="compare-table"')]
        assert set(re.findall(r'data-setting="([^"]+)"', differences)) == {"seed", "training.iterations"}
        assert html.index("compare-differences") < html.index("compare-table")
        assert "86 % of chance (near chance)" in html and "14 % of chance" in html
        same = client.get(f"/ui/compare?run={a}&run={a}&run={b}").text  # duplicates dropped
        assert 'data-setting="seed"' in same


def test_a_sweep_is_drawn_as_parallel_coordinates_of_its_settings_and_rmse(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        experiment = submit(
            client, {"spec": SMOKE, "sweep": {"channels": [2, 4], "placement.kind": ["learned", "fixed"]}}
        )
        assert experiment.status_code in (201, 422)
        if experiment.status_code == 422:  # a fixed layout needs its layout: sweep what stands alone
            experiment = submit(client, {"spec": SMOKE, "sweep": {"channels": [2, 4], "training.lr": [0.01, 0.02]}})
        experiment = experiment.json()
        for rmse in (0.1, 0.2, 0.3, 0.4):
            _complete(client, claim(client).json(), rmse)
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        html = client.get(f"/ui/experiments/{experiment['id']}").text
        figure = html[
            html.index('<figure id="parallel">') : html.index("</figure>", html.index('<figure id="parallel">'))
        ]
        assert figure.count("<polyline") == 4 and figure.count('class="axis"') == 3
        assert ">RMSE</text>" in figure and ">channels</text>" in figure
        assert "#440154" in figure and "#fde725" in figure  # the best run dark, the worst yellow


def test_each_leaderboard_row_stands_beside_chance(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1]}})
        _complete(client, claim(client).json(), 0.05)
        _complete(client, claim(client).json(), 0.07)
        (row,) = client.get("/api/v1/leaderboard", headers=SUBMIT).json()
        assert row["chance_rmse"] == 0.35
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        assert "17 %" in client.get("/ui/leaderboard").text  # 0.06 of 0.35
