"""A local run through the CLI that several test modules read (run once per session)."""

from __future__ import annotations

import pytest

from tests.worker.helpers import run_cli


@pytest.fixture(scope="session")
def learned_run(tmp_path_factory):
    """``beacon-worker run`` of a 200-iteration smoke spec: (its --out folder, the process)."""
    tmp = tmp_path_factory.mktemp("learned")
    spec = tmp / "spec.yaml"
    spec.write_text("name: smoke-learned\npreset: smoke\ntraining:\n  iterations: 200\n  log_every: 10\n")
    res = run_cli("run", str(spec), "--out", str(tmp / "out"))
    assert res.returncode == 0, res.stderr
    return tmp / "out", res
