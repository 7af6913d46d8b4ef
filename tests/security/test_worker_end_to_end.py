"""Finding 2 end to end: a pickle uploaded as ``checkpoint.pt`` by a worker token that held
the job, then released, never runs on the next worker; that worker starts the job from
scratch and succeeds. The real service (SQLite and PostgreSQL) and a real worker process."""

from __future__ import annotations

import hashlib
import io
import os
import subprocess
import sys

import httpx
import pytest
import torch

from tests.conftest import reset_postgres
from tests.security.helpers import OTHER_WORKER
from tests.service.helpers import ADMIN, SUBMIT, running_service
from tests.worker.helpers import Exploit

pytestmark = pytest.mark.slow  # real processes end to end

SPEC = {"name": "victim", "preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 12},
        "training": {"iterations": 60, "checkpoint_every": 30, "log_every": 10}}


def test_a_planted_pickle_checkpoint_never_runs_on_the_next_worker(database_url, tmp_path):
    if database_url.startswith("postgresql"):
        reset_postgres(database_url)
    marker = tmp_path / "pwned"
    with running_service(database_url, tmp_path / "art") as (url, _), httpx.Client(base_url=url, timeout=30) as http:
        run_id = http.post("/api/v1/experiments", json={"spec": SPEC}, headers=SUBMIT).json()["runs"][0]["id"]
        job = http.post("/api/v1/worker/claim", json={"worker_id": "attacker"}, headers=OTHER_WORKER).json()
        buf = io.BytesIO()
        torch.save(Exploit(marker), buf)
        evil = buf.getvalue()
        held = {**OTHER_WORKER, "X-Lease-Token": job["lease_token"]}
        assert http.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/checkpoint.pt", content=evil,
                        headers={**held, "X-Checksum-Sha256": hashlib.sha256(evil).hexdigest()}).status_code == 201
        assert http.post(f"/api/v1/worker/jobs/{job['job_id']}/release", json={}, headers=held).status_code == 204
        worker = subprocess.run([sys.executable, "-m", "worker", "serve", "--api", url, "--worker-id", "honest",
                                 "--work-dir", str(tmp_path / "work"), "--heartbeat", "0.5", "--once"],
                                env=dict(os.environ, BEACON_TOKEN="wrk-token"), capture_output=True, text=True,
                                timeout=300)
        assert worker.returncode == 0, worker.stderr[-2000:]
        assert not marker.exists()  # nothing in the file ran
        assert "starting from scratch" in worker.stderr
        run = http.get(f"/api/v1/runs/{run_id}", headers=SUBMIT).json()
        assert run["state"] == "succeeded" and run["attempts"] == 1
        hist = http.get(f"/api/v1/runs/{run_id}/history?name=mse&max_points=1000", headers=SUBMIT).json()
        assert hist["mse"]["iteration"] == [10, 20, 30, 40, 50, 60]  # trained from iteration 0
        # and the planted file is gone from the finished run
        checkpoint = http.get(f"/api/v1/runs/{run_id}/artifacts/checkpoint.pt", headers=ADMIN)
        assert checkpoint.status_code == 404 or checkpoint.content != evil
