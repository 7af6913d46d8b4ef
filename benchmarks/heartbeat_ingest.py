"""Metric points per second into SQLite and PostgreSQL through the real service while the 8
members of a grouped sweep heartbeat at once (each heartbeat at the 10,000-point cap, one
insert statement each), and the latency of a run listing meanwhile (p50 and p99), beside the
listing's latency with no heartbeats in the same run.

The 8 heartbeating clients are threads of this process using the standard library's HTTP
client with bodies encoded beforehand (so the two cores go to the service, not to JSON
encoding here); each body holds new iterations, so every point is a real insert.

Usage: python benchmarks/heartbeat_ingest.py [--beats 12] [--members 8]"""

from __future__ import annotations

import argparse
import http.client
import json
import statistics
import sys
import tempfile
import threading
import time
import urllib.parse
from pathlib import Path

import httpx

import _common  # noqa: F401
from _common import report

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from tests.conftest import postgres_available, scratch_database  # noqa: E402
from tests.service.helpers import SUBMIT, WORKER, running_service  # noqa: E402

POINTS = 10_000  # the service's cap per heartbeat


def bodies(beats: int) -> list[bytes]:
    out = []
    for b in range(beats):
        metrics = [{"name": "mse", "iteration": b * POINTS + i, "value": 1.0 / (1 + i)} for i in range(POINTS)]
        out.append(json.dumps({"worker_id": "bench", "progress": 0.5, "metrics": metrics}).encode())
    return out


def beat(url: str, job: dict, payloads: list[bytes]) -> None:
    parts = urllib.parse.urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=120)
    headers = {"Authorization": WORKER["Authorization"], "X-Lease-Token": job["lease_token"],
               "Content-Type": "application/json"}
    for payload in payloads:
        conn.request("POST", f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", payload, headers)
        res = conn.getresponse()
        res.read()
        if res.status != 200:
            raise RuntimeError(f"heartbeat answered {res.status}")
    conn.close()


def listing_latencies(http: httpx.Client, experiment_id: int, until: threading.Event | None, count: int) -> list[float]:
    out = []
    while (until is None and len(out) < count) or (until is not None and not until.is_set()):
        started = time.perf_counter()
        http.get(f"/api/v1/runs?experiment_id={experiment_id}&limit=100", headers=SUBMIT).raise_for_status()
        out.append(time.perf_counter() - started)
    return out


def p99(values: list[float]) -> float:
    return statistics.quantiles(values, n=100)[98] if len(values) >= 2 else values[0]


def bench(database_url: str, label: str, beats: int, members: int, processes: int) -> None:
    payloads = bodies(beats)
    with tempfile.TemporaryDirectory() as tmp, running_service(database_url, Path(tmp) / "art",
                                                               BEACON_WORKERS=processes) as (url, _proc):
        with httpx.Client(base_url=url, timeout=120) as http:
            exp = http.post("/api/v1/experiments", headers=SUBMIT, json={
                "spec": {"preset": "smoke"}, "sweep": {"seed": list(range(members))}}).json()
            first = http.post("/api/v1/worker/claim", headers=WORKER,
                              json={"worker_id": "bench", "max_jobs": members}).json()
            jobs = [first, *first["group"]]
            assert len(jobs) == members, len(jobs)
            quiet = listing_latencies(http, exp["id"], None, 50)
            done = threading.Event()
            sampled: list[float] = []
            sampler = threading.Thread(target=lambda: sampled.extend(listing_latencies(http, exp["id"], done, 0)))
            threads = [threading.Thread(target=beat, args=(url, job, payloads)) for job in jobs]
            sampler.start()
            started = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            seconds = time.perf_counter() - started
            done.set()
            sampler.join()
            last = beats * POINTS - 1  # thinning keeps each series' last point
            stored = sum(http.get(f"/api/v1/runs/{job['run_id']}/history?name=mse&max_points=2",
                                  headers=SUBMIT).json()["mse"]["iteration"][-1] == last for job in jobs)
        points = members * beats * POINTS
        report(
            f"heartbeat_ingest_{label}",
            server_processes=processes,
            members=members,
            points=points,
            seconds=seconds,
            points_per_second=points / seconds,
            target_points_per_second=100_000,
            ratio_to_target=points / seconds / 100_000,
            runs_with_history=stored,
        )
        report(
            f"run_listing_{label}",
            samples_quiet=len(quiet),
            quiet_p50_ms=statistics.median(quiet) * 1e3,
            quiet_p99_ms=p99(quiet) * 1e3,
            busy_p50_ms=statistics.median(sampled) * 1e3,
            busy_p99_ms=p99(sampled) * 1e3,
            busy_samples=len(sampled),
            p99_ratio_busy_to_quiet=p99(sampled) / p99(quiet),
        )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--beats", type=int, default=12, help="heartbeats of 10,000 points per member")
    parser.add_argument("--members", type=int, default=8)
    parser.add_argument("--server-processes", type=int, default=2, help="BEACON_WORKERS of the service")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bench(f"sqlite:///{tmp}/ingest.db", "sqlite", args.beats, args.members, args.server_processes)
    if postgres_available():
        with scratch_database("beacon_bench") as url:
            bench(url, "postgres", args.beats, args.members, args.server_processes)
    else:
        print("[heartbeat_ingest_postgres] skipped: PostgreSQL unreachable")


if __name__ == "__main__":
    main()
