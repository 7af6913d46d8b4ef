"""A short soak (``benchmarks/soak.py``): workers killed with SIGKILL while they hold jobs,
two service processes on PostgreSQL, and every job still done exactly once with its metric
series whole (the soak itself asserts each promise; the full one is the benchmark)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from tests.conftest import _require_postgres, scratch_database

pytestmark = [pytest.mark.slow, pytest.mark.postgres]  # real processes end to end
ROOT = Path(__file__).resolve().parents[1]


def load_soak():
    spec = importlib.util.spec_from_file_location("soak", ROOT / "benchmarks" / "soak.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_killed_workers_lose_no_job_and_no_metric_point(tmp_path):
    _require_postgres()
    soak = load_soak()
    with scratch_database("beacon_soak") as url:
        # three kills, each of a worker holding a job, two seconds apart: the 48 jobs outlast them
        # on an idle machine too (24 jobs, five seconds apart, were all done after two kills)
        figures = soak.soak(url, workers=4, jobs=48, kill_every=2.0, max_kills=3, service_processes=2,
                            lease_seconds=10.0, timeout=480.0, folder=tmp_path, log=lambda _line: None)
    assert figures["kills"] == 3  # the soak killed workers in the middle of their jobs ...
    assert sum(n for attempts, n in figures["attempts"].items() if attempts > 1) >= 1  # ... and they were redone
    assert figures["metric_points"] == 48 * 5 * 10  # five series of ten points per run, each once
    assert figures["claims"] >= 48 and figures["claim_p50_ms"] > 0
