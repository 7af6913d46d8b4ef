"""``beacon-service serve``'s log options, as a process."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.service.helpers import free_port, wait_healthy

pytestmark = pytest.mark.slow  # a real service process per test (docs/testing.md)


def test_serve_logs_json_lines_and_refuses_an_unknown_level(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "service", "serve", "--log-level", "loud"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("error: --log-level: unknown log level 'loud'")
    port = free_port()
    env = {**os.environ, "BEACON_DATABASE_URL": f"sqlite:///{tmp_path / 'db.sqlite'}",
           "BEACON_ARTIFACT_DIR": str(tmp_path / "art"), "BEACON_TOKENS": json.dumps({"secret-token": ["submit"]})}
    proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--port", str(port), "--json"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", proc)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    events = [json.loads(line) for line in err.splitlines() if line.startswith("{")]
    started = next(e for e in events if e["event"] == "service.started")
    assert started["address"] == f"127.0.0.1:{port}" and started["tokens"] == 1
    assert "secret-token" not in err
