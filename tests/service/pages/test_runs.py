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


def test_private_files_follow_one_rule_on_the_pages_and_in_the_api(migrated_url, tmp_path):
    """A submit token sees that a run has a checkpoint (its name) but cannot read it, on the
    pages as in the API (the page listed it to admins alone before); an admin reads it."""
    import hashlib

    with make_client(migrated_url, tmp_path) as client:
        run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
        job = claim(client).json()
        data = b"not really a checkpoint"
        put = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/checkpoint.pt", content=data,
                         headers=held(job, **{"X-Checksum-Sha256": hashlib.sha256(data).hexdigest()}))
        assert put.status_code == 201, put.text
        names = [a["name"] for a in client.get(f"/api/v1/runs/{run_id}/artifacts", headers=SUBMIT).json()]
        assert "checkpoint.pt" in names
        assert client.get(f"/api/v1/runs/{run_id}/artifacts/checkpoint.pt", headers=SUBMIT).status_code == 403
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        assert "checkpoint.pt" in client.get(f"/ui/runs/{run_id}").text
        assert client.get(f"/ui/runs/{run_id}/files/checkpoint.pt").status_code == 403
        admin = {"Authorization": "Bearer adm-token"}
        assert client.get(f"/api/v1/runs/{run_id}/artifacts/checkpoint.pt", headers=admin).content == data


def test_a_survey_runs_page_tables_every_method_beside_the_reference_and_chance(client, tmp_path):
    from tests.service.pages.test_datasets import finish_survey_run, signed_in, upload

    run_id, survey = finish_survey_run(client, upload(client), tmp_path, methods=("knn", "ranging"))
    page = signed_in(client).get(f"/ui/runs/{run_id}")
    assert page.status_code == 200 and 'id="survey-table"' in page.text
    table = page.text.split('id="survey-table"', 1)[1].split("</table>", 1)[0]
    best = survey["dataset"]["best_method"]
    assert f"<td>{best} <strong>(the pick)</strong>" in table  # chosen on validation, said so
    for name in ("knn", "ranging", "reference-knn", "chance"):
        assert f"<td>{name}" in table
    assert "P75 (EvAAL)" in table and "CE95 (ISO/IEC 18305)" in table
    # each cell is the result's own figure
    p75 = survey["methods"][best]["p75"]
    assert f"<td>{p75:.3g}</td>" in table
    assert "never on the test points" in page.text
