"""The figures the trust issue asks for, through the real service over HTTP:

- read-after-write misses on SQLite and PostgreSQL (``POST /experiments`` then at once
  ``GET /experiments/{id}``; a heartbeat then its history point), target 0;
- the service's RSS growth while an unauthenticated client sends a 300 MB chunked body,
  target < 20 MB (it is refused before the body is read);
- the time of one 10,000-point heartbeat (the cap), beside a 100-point one in the same run.

Usage: python benchmarks/service_trust.py [--tries 1000]"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import httpx

import _common  # noqa: F401
from _common import report

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from tests.conftest import postgres_available, scratch_database  # noqa: E402
from tests.service.helpers import SUBMIT, WORKER, running_service  # noqa: E402


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


def read_after_write(http: httpx.Client, tries: int) -> tuple[int, int]:
    misses = beat_misses = 0
    for _ in range(tries):
        made = http.post("/api/v1/experiments", json={"spec": {"preset": "smoke"}}, headers=SUBMIT)
        made.raise_for_status()
        misses += http.get(f"/api/v1/experiments/{made.json()['id']}", headers=SUBMIT).status_code != 200
    job = http.post("/api/v1/worker/claim", json={"worker_id": "bench"}, headers=WORKER).json()
    held = {**WORKER, "X-Lease-Token": job["lease_token"]}
    for i in range(tries):
        http.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held,
                  json={"metrics": [{"name": "mse", "iteration": i, "value": 1.0}]}).raise_for_status()
        hist = http.get(f"/api/v1/runs/{job['run_id']}/history?name=mse&max_points=100000", headers=SUBMIT).json()
        beat_misses += hist.get("mse", {}).get("iteration", [None])[-1] != i
    return misses, beat_misses


def heartbeat_seconds(http: httpx.Client, points: int, repeats: int = 5) -> float:
    http.post("/api/v1/experiments", json={"spec": {"preset": "smoke"}}, headers=SUBMIT).raise_for_status()
    job = http.post("/api/v1/worker/claim", json={"worker_id": "bench"}, headers=WORKER).json()
    held = {**WORKER, "X-Lease-Token": job["lease_token"]}
    best, start = float("inf"), 0
    for _ in range(repeats):
        body = {"metrics": [{"name": "mse", "iteration": start + i, "value": 1.0 / (i + 1)} for i in range(points)]}
        started = time.perf_counter()
        http.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held, json=body).raise_for_status()
        best = min(best, time.perf_counter() - started)
        start += points
    return best


def unauthenticated_upload_growth(url: str, pid: int, megabytes: int = 300) -> float:
    httpx.get(url + "/healthz")
    before = rss_mb(pid)

    def chunks():
        block = b" " * (1 << 20)
        for _ in range(megabytes):
            yield block

    try:
        httpx.post(url + "/api/v1/experiments", content=chunks(), timeout=120,
                   headers={"Content-Type": "application/json"})
    except httpx.HTTPError:
        pass  # refused and hung up on before the body was sent: the point
    return rss_mb(pid) - before


def bench(database_url: str, label: str, tries: int) -> None:
    with tempfile.TemporaryDirectory() as tmp, running_service(database_url, Path(tmp) / "art") as (url, proc):
        with httpx.Client(base_url=url, timeout=60) as http:
            misses, beat_misses = read_after_write(http, tries)
            report(f"read_after_write_{label}", tries=tries, experiment_misses=misses, history_misses=beat_misses)
            small, big = heartbeat_seconds(http, 100), heartbeat_seconds(http, 10_000)
            report(f"heartbeat_{label}", points_100_ms=small * 1e3, points_10000_ms=big * 1e3,
                   ratio=big / small, us_per_point=big / 10_000 * 1e6)
        report(f"unauthenticated_300mb_{label}", rss_growth_mb=unauthenticated_upload_growth(url, proc.pid),
               target_mb=20)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tries", type=int, default=1000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bench(f"sqlite:///{tmp}/trust.db", "sqlite", args.tries)
    if postgres_available():
        with scratch_database("beacon_bench") as url:
            bench(url, "postgres", args.tries)
    else:
        print("[service_trust_postgres] skipped: PostgreSQL unreachable")


if __name__ == "__main__":
    main()
