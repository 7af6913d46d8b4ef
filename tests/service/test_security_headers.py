"""Every response carries the security headers (#33): the API's JSON, its errors, artifact
downloads and pictures, the docs and the pages, on SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib

import pytest

from tests.service.helpers import SMOKE, SUBMIT, claim, held, submit


def _checked(response, csp_has: str) -> None:
    h = response.headers
    assert h["x-content-type-options"] == "nosniff", response.url
    assert h["x-frame-options"] == "DENY" and h["referrer-policy"] == "same-origin"
    assert "frame-ancestors 'none'" in h["content-security-policy"] and csp_has in h["content-security-policy"]


@pytest.mark.parametrize("path,status", [("/api/v1/runs", 200), ("/api/v1/runs/77", 404), ("/healthz", 200),
                                         ("/openapi.json", 200)])
def test_api_responses_and_their_errors_carry_the_headers(client, path, status):
    response = client.get(path, headers=SUBMIT)
    assert response.status_code == status
    _checked(response, "default-src 'none'")


def test_a_refused_token_and_the_docs_and_the_pages_carry_them_too(client):
    refused = client.get("/api/v1/runs", headers={"Authorization": "Bearer nobody"})
    assert refused.status_code == 401
    _checked(refused, "sandbox")
    for path in ("/docs", "/redoc"):
        _checked(client.get(path), "script-src 'self' 'unsafe-inline'")
    _checked(client.get("/ui/sign-in"), "script-src 'self' 'wasm-unsafe-eval'")


def test_an_artifact_download_is_sandboxed_and_not_sniffed(client):
    submit(client, {"spec": SMOKE})
    job = claim(client).json()
    body = b"<html><script>alert(1)</script></html>"
    put = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/recording.rrd", content=body,
                     headers=held(job, **{"X-Checksum-Sha256": hashlib.sha256(body).hexdigest()}))
    assert put.status_code == 201, put.text
    download = client.get(f"/api/v1/runs/{job['run_id']}/artifacts/recording.rrd", headers=SUBMIT)
    assert download.status_code == 200 and download.content == body
    _checked(download, "sandbox")


@pytest.mark.parametrize("written", ["1.0", "+1", "1e0", "01x", "１"])
def test_an_id_in_a_path_is_digits_alone(client, written):
    from tests.service.helpers import ADMIN

    submit(client, {"spec": SMOKE})
    assert client.get("/api/v1/runs/1", headers=SUBMIT).status_code == 200
    refused = client.delete(f"/api/v1/runs/{written}", headers=ADMIN)
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"][-1] == "run_id"
    assert client.get("/api/v1/runs/1", headers=SUBMIT).status_code == 200  # nothing deleted
    assert client.get(f"/ui/runs/{written}").status_code in (401, 303, 404, 422)
