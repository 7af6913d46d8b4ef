"""Calls of the worker protocol, as a worker (or an attacker holding a worker token) makes them."""

from __future__ import annotations

import hashlib

from tests.service.helpers import SMOKE, SUBMIT, WORKER, held, result_doc  # noqa: F401 (re-exported)

OTHER_WORKER = {"Authorization": "Bearer wrk2-token"}


def submit(client, spec=None, **body) -> dict:
    res = client.post("/api/v1/experiments", json={"spec": spec or SMOKE, **body}, headers=SUBMIT)
    assert res.status_code == 201, res.text
    return res.json()


def claim(client, worker_id="victim", headers=WORKER) -> dict:
    res = client.post("/api/v1/worker/claim", json={"worker_id": worker_id}, headers=headers)
    assert res.status_code == 200, res.text
    return res.json()


def upload(client, job: dict, name: str, data: bytes, headers=None):
    headers = headers if headers is not None else held(job)
    return client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/{name}", content=data,
                      headers={**headers, "X-Checksum-Sha256": hashlib.sha256(data).hexdigest()})
