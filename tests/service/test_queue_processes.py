"""Several real processes claim from one queue served by real uvicorn processes."""

import json
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.service.helpers import SUBMIT, running_service

pytestmark = pytest.mark.slow  # real processes end to end

CLAIMER = str(Path(__file__).with_name("claimer.py"))


@pytest.mark.parametrize(("server_processes", "max_jobs"), [(1, 1), (2, 1), (2, 8)])
def test_every_job_claimed_exactly_once(database_url, tmp_path, server_processes, max_jobs):
    """Four claiming processes against one or two server processes (BEACON_WORKERS), claiming
    one job at a time or groups of up to 8."""
    with running_service(database_url, tmp_path / "art", BEACON_WORKERS=server_processes) as (url, _proc):
        body = {"spec": {"preset": "smoke"}, "sweep": {"seed": list(range(60))}}
        exp = httpx.post(url + "/api/v1/experiments", json=body, headers=SUBMIT, timeout=60).json()
        expected = len(exp["runs"])
        procs = [subprocess.Popen([sys.executable, CLAIMER, url, f"claimer-{i}", str(max_jobs)], stdout=subprocess.PIPE)
                 for i in range(4)]
        claimed = []
        for p in procs:
            out, _ = p.communicate(timeout=240)
            assert p.returncode == 0
            claimed += json.loads(out)
        assert len(claimed) == expected == 60
        assert len(set(claimed)) == len(claimed)  # no double claims
        runs = httpx.get(url + f"/api/v1/runs?experiment_id={exp['id']}&state=succeeded&limit=500",
                         headers=SUBMIT).json()
        assert runs["total"] == 60  # none lost
        assert all(r["attempts"] == 1 for r in runs["items"])
