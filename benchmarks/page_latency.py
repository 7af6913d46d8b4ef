"""The pages' latency with 100,000 runs (1,000 experiments of 100 sweep points) through the real
service (uvicorn subprocess, a signed-in cookie), on SQLite and PostgreSQL: p50 / p99 of each
list page (experiments, filtered, an experiment's table, leaderboard, queue, maps) against the
200 ms target, and of a run page (spec, metrics, placement, error map, 3 x 2,000 history
points) and its curves' JSON against 300 ms.

Filling 100,000 runs takes minutes: ``--database-url`` measures one database, filled on the
first use and reused (only migrated) after, so repeated measurements pay it once."""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
from sqlalchemy import func, insert, select

import _common  # noqa: F401
from _common import report
from beaconlib import JobState

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from service.db import Database  # noqa: E402
from service.migrate import upgrade  # noqa: E402
from service.models import Experiment, Job, MetricPoint, Run  # noqa: E402
from tests.conftest import postgres_available, scratch_database  # noqa: E402
from tests.service.helpers import SUBMIT, free_port, service_env, sign_in_form, wait_healthy  # noqa: E402

STATES = [JobState.SUCCEEDED] * 7 + [JobState.FAILED, JobState.QUEUED, JobState.CANCELLED]
POINTS = 100  # runs per experiment
GRID = 40  # the error map's cells a side


def populated(url: str, runs: int) -> int:
    """The database at ``url`` migrated to head and holding ``runs`` benchmark runs (filled
    when it holds none; refused when it holds another number); the id of the run with a full
    history."""
    upgrade(url)
    db = Database(url)
    try:
        with db.session() as s:
            held = s.scalar(select(func.count()).select_from(Run))
            full = s.scalar(select(func.max(MetricPoint.run_id)))
    finally:
        db.dispose()
    if held == 0:
        return populate(url, runs)
    if held != runs or full is None:
        raise SystemExit(f"{url} holds {held} runs, not the benchmark's {runs}: use an empty database")
    return full


def populate(url: str, runs: int) -> int:
    """``runs`` runs in experiments of ``POINTS``; the id of the run with a full history."""
    db = Database(url)
    rng = random.Random(0)
    now = datetime.now(UTC)
    experiments = -(-runs // POINTS)
    grid = {"x": [(i + 0.5) / GRID for i in range(GRID)], "y": [(i + 0.5) / GRID for i in range(GRID)],
            "metric": "rmse", "values": [[rng.uniform(0.01, 0.2) for _ in range(GRID)] for _ in range(GRID)]}
    placement = {"channels": 8, "beacons": [{"x": rng.random(), "y": rng.random(), "channel": rng.randrange(8)}
                                            for _ in range(40)]}
    with db.session() as s:
        s.execute(insert(Experiment), [
            {"id": e, "name": f"sweep {e} channels x seeds", "submitted": {}, "spec": {"name": f"sweep {e}"},
             "sweep": {"channels": [4, 8], "seed": list(range(POINTS // 2))}, "priority": 0, "body_sha256": "0",
             "created_at": now} for e in range(1, experiments + 1)])
    batch = 10_000
    for start in range(1, runs + 1, batch):
        run_rows, job_rows = [], []
        for i in range(start, min(start + batch, runs + 1)):
            state = rng.choice(STATES) if i < runs - 200 else JobState.RUNNING  # the newest still run
            rmse = rng.uniform(0.03, 0.3) if state == JobState.SUCCEEDED else None
            point = {"channels": 4 if i % 2 else 8, "seed": (i - 1) % POINTS // 2}
            run_rows.append({"id": i, "experiment_id": (i - 1) // POINTS + 1, "map_id": rng.choice([1, 2, 3]),
                             "sweep_point": point, "spec": {"name": "learned", "seed": point["seed"], **point},
                             "kind": "localization", "method": "learned/learned", "propagation": "standard",
                             "channels": point["channels"], "seed": point["seed"], "training_preset": "quick",
                             "protocol": "uniform", "rmse": rmse, "max_error": None if rmse is None else 2 * rmse,
                             "num_beacons": rng.randint(5, 60), "metrics": None if rmse is None else {"rmse": rmse},
                             "placement": placement if rmse else None, "error_map": grid if rmse else None,
                             "config_key": f"channels={point['channels']}", "created_at": now})
            job_rows.append({"id": i, "run_id": i, "state": state, "priority": 0, "attempts": 1, "max_attempts": 3,
                             "cancel_requested": False, "progress": 1.0 if state != JobState.RUNNING else 0.4,
                             "lease_owner": "w" if state == JobState.RUNNING else None,
                             "lease_expires_at": now + timedelta(days=1) if state == JobState.RUNNING else None,
                             "lease_token_sha256": "0" * 64 if state == JobState.RUNNING else None,
                             "started_at": now, "created_at": now})
        with db.session() as s:
            s.execute(insert(Run), run_rows)
            s.execute(insert(Job), job_rows)
    full = next(r["id"] for r in reversed(run_rows) if r["rmse"] is not None)
    with db.session() as s:
        s.execute(insert(MetricPoint), [{"run_id": full, "name": name, "iteration": it, "value": 1.0 / it}
                                        for name in ("loss", "mse", "beacons") for it in range(1, 2001)])
    if url.startswith("postgresql"):  # planner statistics as autovacuum would soon leave them
        with db.engine.begin() as conn:
            conn.exec_driver_sql("ANALYZE")
    db.dispose()
    return full


@contextmanager
def serving(url: str, artifact_dir: Path):
    """The real service (``beacon-service serve``) on ``url``; its start (the planner
    statistics of 100,000 runs) is given 10 minutes on a busy machine."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "service", "serve"], cwd=ROOT,
                            env=service_env(url, artifact_dir, BEACON_PORT=port), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", proc, timeout=600)
        yield f"http://127.0.0.1:{port}"
    finally:
        proc.terminate()
        proc.wait(30)


def timed(client: httpx.Client, path: str, requests: int) -> tuple[float, float]:
    client.get(path).raise_for_status()  # warm: the first request of a page compiles its template
    latencies = []
    for _ in range(requests):
        t = time.perf_counter()
        res = client.get(path)
        latencies.append((time.perf_counter() - t) * 1e3)
        res.raise_for_status()
    latencies.sort()
    return latencies[len(latencies) // 2], latencies[max(0, int(len(latencies) * 0.99) - 1)]


def bench(url: str, label: str, runs: int, requests: int, only: set[str] | None = None) -> None:
    started = time.perf_counter()
    full = populated(url, runs)
    setup = time.perf_counter() - started
    newest = -(-runs // POINTS)
    pages = {
        "experiments": ("/ui/experiments", 200),
        "experiments_filtered": ("/ui/experiments?state=running&map=map1&kind=localization&q=sweep", 200),
        "experiments_by_map": ("/ui/experiments?map=map2", 200),  # a third of the runs
        "experiments_succeeded": ("/ui/experiments?state=succeeded&page=4", 200),  # 70 % of the runs
        "experiments_page_20": ("/ui/experiments?page=20", 200),
        "experiment_100_runs": (f"/ui/experiments/{newest - 3}?sort=-rmse", 200),
        "leaderboard": ("/ui/leaderboard", 200),  # the page keeps its rows until a run succeeds
        "leaderboard_api": ("/api/v1/leaderboard", 200),  # grouped afresh on every request
        "queue": ("/ui/queue", 200),
        "maps": ("/ui/maps", 200),
        "run": (f"/ui/runs/{full}", 300),
        "run_history_json": (f"/ui/runs/{full}/history.json", 300),
    }
    with tempfile.TemporaryDirectory() as tmp, serving(url, Path(tmp) / "art") as api:
        client = httpx.Client(base_url=api, timeout=600, headers=SUBMIT)  # the API's token, the pages' cookie
        assert sign_in_form(client, "sub-token").status_code in (200, 303)
        for name, (path, target) in pages.items():
            if only and name not in only:
                continue
            p50, p99 = timed(client, path, requests)
            report(f"page_latency_{label}_{name}", runs=runs, p50_ms=p50, p99_ms=p99, target_p99_ms=target,
                   ratio_to_target=p99 / target)
    print(f"[page_latency_{label}] setup_s={setup:.1f}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=100_000)
    parser.add_argument("--requests", type=int, default=100)
    parser.add_argument("--database-url", help="measure this database only (filled on first use, reused after); "
                                               "by default a scratch SQLite file and a scratch PostgreSQL database")
    parser.add_argument("--only", help="comma-separated page names (experiments, leaderboard, run, ...)")
    args = parser.parse_args()
    if args.database_url:
        label = "postgres" if args.database_url.startswith("postgresql") else "sqlite"
        bench(args.database_url, label, args.runs, args.requests, set(args.only.split(",")) if args.only else None)
        return
    with tempfile.TemporaryDirectory() as tmp:
        bench(f"sqlite:///{tmp}/runs.db", "sqlite", args.runs, args.requests)
    if postgres_available():
        with scratch_database("beacon_bench") as url:
            bench(url, "postgres", args.runs, args.requests)
    else:
        print("[page_latency_postgres] skipped: PostgreSQL unreachable")


if __name__ == "__main__":
    main()
