"""100,000 runs with metrics: list filtered by map and state, ordered by rmse, first page —
p50/p99 latency through the real API, and the service's peak RSS, on SQLite and PostgreSQL."""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx
from sqlalchemy import insert

import _common  # noqa: F401
from _common import report
from beaconlib import JobState

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from service.db import Database  # noqa: E402
from service.migrate import upgrade  # noqa: E402
from service.models import Experiment, Job, MetricPoint, Run  # noqa: E402
from tests.conftest import postgres_available, scratch_database  # noqa: E402
from tests.service.helpers import SUBMIT, running_service  # noqa: E402

STATES = [JobState.SUCCEEDED] * 7 + [JobState.FAILED, JobState.QUEUED, JobState.CANCELLED]


def populate(url: str, runs: int) -> None:
    upgrade(url)
    db = Database(url)
    rng = random.Random(0)
    now = datetime.now(UTC)
    with db.session() as s:
        s.execute(insert(Experiment), [{"id": 1, "name": "bulk", "submitted": {}, "spec": {}, "priority": 0,
                                        "body_sha256": "0", "created_at": now}])
    batch = 10_000
    for start in range(1, runs + 1, batch):
        ids = range(start, min(start + batch, runs + 1))
        run_rows, job_rows, metric_rows = [], [], []
        for i in ids:
            state = rng.choice(STATES)
            rmse = rng.uniform(0.03, 0.3) if state == JobState.SUCCEEDED else None
            run_rows.append(
                {
                    "id": i,
                    "experiment_id": 1,
                    "map_id": rng.choice([1, 2, 3]),
                    "sweep_point": {},
                    "spec": {"seed": i},
                    "kind": "localization",
                    "method": rng.choice(["learned/learned", "nbp:beacon9/knn"]),
                    "propagation": "standard",
                    "channels": 8,
                    "rmse": rmse,
                    "max_error": None if rmse is None else 2 * rmse,
                    "num_beacons": rng.randint(5, 600),
                    "metrics": None if rmse is None else {"rmse": rmse},
                    "created_at": now,
                }
            )
            job_rows.append({"id": i, "run_id": i, "state": state, "priority": 0, "attempts": 1, "max_attempts": 3,
                             "cancel_requested": False, "progress": 1.0, "created_at": now})
            metric_rows += [{"run_id": i, "name": "mse", "iteration": it, "value": 1.0 / it} for it in (100, 200, 300)]
        with db.session() as s:
            s.execute(insert(Run), run_rows)
            s.execute(insert(Job), job_rows)
            s.execute(insert(MetricPoint), metric_rows)
    # PostgreSQL: planner statistics as autovacuum would soon leave them (committed: those
    # gathered in a rolled-back transaction are thrown away). SQLite: the service refreshes
    # its own at start (Database.refresh_statistics).
    if url.startswith("postgresql"):
        with db.engine.begin() as conn:
            conn.exec_driver_sql("ANALYZE")
    db.dispose()


def service_peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def bench(url: str, label: str, runs: int, requests: int) -> None:
    started = time.perf_counter()
    populate(url, runs)
    setup = time.perf_counter() - started
    with tempfile.TemporaryDirectory() as tmp, running_service(url, Path(tmp) / "art") as (api, proc):
        client = httpx.Client(base_url=api, headers=SUBMIT, timeout=60)
        query = "/api/v1/runs?map=map1&state=succeeded&order_by=metrics.rmse&limit=50"
        first = client.get(query).json()
        assert len(first["items"]) == 50 and first["items"][0]["rmse"] <= first["items"][-1]["rmse"]
        latencies = []
        for _ in range(requests):
            t = time.perf_counter()
            client.get(query).raise_for_status()
            latencies.append((time.perf_counter() - t) * 1e3)
        latencies.sort()
        p50, p99 = latencies[len(latencies) // 2], latencies[int(len(latencies) * 0.99) - 1]
        report(f"run_search_{label}", runs=runs, matching=first["total"], setup_s=setup, p50_ms=p50, p99_ms=p99,
               target_p99_ms=200, ratio_to_target=p99 / 200, service_peak_rss_mb=service_peak_rss_mb(proc.pid))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=100_000)
    parser.add_argument("--requests", type=int, default=200)
    parser.add_argument("--postgres", default=None, help="a database to empty and use (default: a scratch one)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bench(f"sqlite:///{tmp}/runs.db", "sqlite", args.runs, args.requests)
    if postgres_available():
        with scratch_database("beacon_bench") as url:
            bench(args.postgres or url, "postgres", args.runs, args.requests)
    else:
        print("[run_search_postgres] skipped: PostgreSQL unreachable")


if __name__ == "__main__":
    main()
