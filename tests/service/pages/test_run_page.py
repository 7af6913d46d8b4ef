"""The run page's smaller promises: a fixed layout shows no temperature or lambda plot, the
placement is not called final before there is one, a retried run shows no earlier start,
the max error says what it is, the sign-in line says whether anonymous reading is on, and
the pages have an icon."""

from __future__ import annotations

from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, SUBMIT, claim, held, sign_in_form, submit


def test_a_fixed_layouts_page_plots_no_temperature_and_calls_no_placement_final_before_one(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        fixed = submit(client, {"spec": {**SMOKE, "placement": {"kind": "fixed", "layout": "grid", "count": 4}}}).json()
        learned = submit(client, {"spec": {**SMOKE, "placement": {"kind": "learned"}}}).json()
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        fixed_page = client.get(f"/ui/runs/{fixed['runs'][0]['id']}").text
        learned_page = client.get(f"/ui/runs/{learned['runs'][0]['id']}").text
        assert 'id="chart-alpha"' not in fixed_page and 'id="chart-lambda"' not in fixed_page
        assert 'id="chart-alpha"' in learned_page and 'id="chart-lambda"' in learned_page
        assert "final placement" not in fixed_page and "the placement appears when the run finishes" in fixed_page
        assert "largest squared error in each block" in fixed_page  # what the paper's max error is
        assert client.get("/ui/static/favicon.svg").status_code == 200 and 'rel="icon"' in fixed_page


def test_a_retried_run_shows_no_earlier_start(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
        job = claim(client).json()
        assert client.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()["started_at"] is not None
        client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                    json={"worker_id": "w1", "error": "boom", "retryable": False})
        retried = client.post(f"/api/v1/runs/{run_id}/retry", headers=SUBMIT).json()
        assert retried["state"] == "queued" and retried["started_at"] is None and retried["finished_at"] is None


def test_the_sign_in_line_says_whether_anonymous_reading_is_on(migrated_url, tmp_path):
    for anonymous, words in ((False, "not signed in"), (True, "reading anonymously")):
        with make_client(migrated_url, tmp_path, anonymous_read=anonymous) as client:
            assert f'<span id="who">{words}</span>' in client.get("/ui/sign-in").text
