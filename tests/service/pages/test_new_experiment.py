"""Runs started from the pages: the spec form (JSON or YAML, each refusal at its field, the
form kept as sent), "run again with changes" prefilled from a run, and the same sign-in and
CSRF rules as every other change."""

from __future__ import annotations

import html
import re

from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, SUBMIT, sign_in_form, submit


def _csrf(page: str) -> str:
    return re.search(r'name="csrf" value="([0-9a-f]*)"', page).group(1)


def _textarea(page: str, name: str) -> str:
    return html.unescape(re.search(rf'<textarea id="{name}"[^>]*>(.*?)</textarea>', page, re.S).group(1))


def test_a_run_is_queued_again_with_changes_from_its_page(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        run_id = submit(client, {"spec": {**SMOKE, "seed": 3, "training": {"iterations": 150}}}).json()["runs"][0]["id"]
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        assert f'href="/ui/new?from_run={run_id}"' in client.get(f"/ui/runs/{run_id}").text
        page = client.get(f"/ui/new?from_run={run_id}").text
        prefilled = _textarea(page, "spec")
        assert '"iterations": 150' in prefilled and '"seed": 3' in prefilled and '"preset": "smoke"' in prefilled
        changed = prefilled.replace('"iterations": 150', '"iterations": 120')
        res = client.post("/ui/new", data={"csrf": _csrf(page), "spec": changed, "sweep": "seed: [0, 1]",
                                           "priority": "5"}, follow_redirects=False)
        assert res.status_code == 303, res.text
        experiment_id = int(res.headers["location"].rsplit("/", 1)[1])
        made = client.get(f"/api/v1/experiments/{experiment_id}", headers=SUBMIT).json()
        assert made["priority"] == 5 and [r["sweep_point"]["seed"] for r in made["runs"]] == [0, 1]
        assert made["spec"]["training"]["iterations"] == 120 and made["spec"]["name"] == "t"


def test_each_refusal_is_shown_at_its_field_and_nothing_is_queued(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        token = _csrf(client.get("/ui/new").text)
        cases = [({"spec": "{preset: smoke"}, "spec", "not JSON or YAML (line"),
                 ({"spec": '{"preset": "smoke", "training": {"iterations": -1}}'}, "spec.training.iterations", ""),
                 ({"spec": '{"preset": "smoke", "map": "nowhere"}'}, "spec.map", ""),
                 ({"spec": "[1, 2]"}, "spec", "mapping of settings"),
                 ({"spec": '{"preset": "smoke"}', "sweep": '{"seed": []}'}, "sweep.seed", ""),
                 ({"spec": '{"preset": "smoke"}', "priority": "high"}, "priority", "integer")]
        for form, field, words in cases:
            res = client.post("/ui/new", data={"csrf": token, **form})
            assert res.status_code == 422 and "text/html" in res.headers["content-type"], (form, res.text[:200])
            fields = re.findall(r'<li data-field="([^"]+)">', res.text)
            assert field in fields, (form, fields)
            assert words in res.text and _textarea(res.text, "spec") == form["spec"]
        assert client.get("/api/v1/experiments", headers=SUBMIT).json()["items"] == []
        # the same rules as every change: the session's CSRF token, a submit token
        assert client.post("/ui/new", data={"spec": '{"preset": "smoke"}'}).status_code == 403
    with make_client(migrated_url, tmp_path, anonymous_read=True) as reader:
        page = reader.get("/ui/new")
        assert page.status_code == 200 and 'id="new-needs-submit"' in page.text
        assert reader.post("/ui/new", data={"spec": '{"preset": "smoke"}'}).status_code == 401
