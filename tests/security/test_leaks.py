"""Finding 7: what anonymous readers (and the process itself) hold and show."""

from __future__ import annotations

import hashlib
import json

from service.app import create_app
from service.settings import Settings
from tests.security.helpers import claim, held, submit, upload
from tests.service.helpers import ADMIN, SUBMIT, TOKENS


def test_anonymous_read_shows_no_checkpoint_worker_or_traceback(database_url, tmp_path):
    from tests.security.conftest import make_client

    with make_client(database_url, tmp_path, anonymous_read=True) as client:
        runs = submit(client, sweep={"seed": [1, 2]})["runs"]
        job = claim(client, "host-a-1234")
        assert upload(client, job, "checkpoint.pt", b"weights").status_code == 201
        running = client.get(f"/api/v1/runs/{job['run_id']}").json()
        assert running["state"] == "running" and running["worker"] is None  # anonymous: no worker id
        assert client.get(f"/api/v1/runs/{job['run_id']}", headers=SUBMIT).json()["worker"] == "host-a-1234"
        assert [a["name"] for a in client.get(f"/api/v1/runs/{job['run_id']}/artifacts").json()] == []
        for headers in ({}, SUBMIT):
            res = client.get(f"/api/v1/runs/{job['run_id']}/artifacts/checkpoint.pt", headers=headers)
            assert res.status_code in (401, 403) and b"weights" not in res.content
        assert client.get(f"/api/v1/runs/{job['run_id']}/artifacts/checkpoint.pt", headers=ADMIN).content == b"weights"

        trace = 'Traceback (most recent call last):\n  File "/home/ops/secret/worker.py", line 1\nOSError: x'
        failed = client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                             json={"error": "OSError: x", "traceback": trace, "retryable": False})
        assert failed.status_code == 204
        run = client.get(f"/api/v1/runs/{job['run_id']}").json()
        assert run["error"] == "OSError: x" and "/home/ops" not in json.dumps(run)
        assert client.get(f"/api/v1/runs/{job['run_id']}/artifacts/traceback.txt").status_code in (401, 403)
        assert client.get(f"/api/v1/runs/{job['run_id']}/artifacts/traceback.txt", headers=ADMIN).text == trace
        # a multi-line error is refused, naming the field (it would be shown to everyone)
        other = claim(client)
        assert other["run_id"] == runs[1]["id"]
        res = client.post(f"/api/v1/worker/jobs/{other['job_id']}/fail", headers=held(other),
                          json={"error": trace, "retryable": True})
        assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "error"]


def test_the_process_holds_tokens_only_as_digests(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}", artifact_dir=tmp_path / "a", tokens=TOKENS)
    app = create_app(settings)
    held_text = repr(settings) + repr(vars(app.state)) + settings.model_dump_json()
    for token in TOKENS:
        assert token not in held_text
        assert "sha256:" + hashlib.sha256(token.encode()).hexdigest() in settings.tokens
    # a digest can be configured directly, so the plaintext need not be in the environment either
    digest = "sha256:" + hashlib.sha256(b"only-the-operator-knows").hexdigest()
    assert Settings(tokens={digest: ["submit"]}).tokens == {digest: frozenset({"submit"})}


def test_a_missing_token_and_a_wrong_one_say_which(client):
    missing = client.get("/api/v1/runs")
    wrong = client.get("/api/v1/runs", headers={"Authorization": "Bearer nope"})
    assert missing.status_code == wrong.status_code == 401
    assert "authentication required" in missing.json()["detail"] and wrong.json()["detail"] == "invalid token"
