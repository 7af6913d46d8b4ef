"""Claims per second through the real API with 4 and 16 concurrent claiming processes, on
SQLite and PostgreSQL; double claims are counted (must be zero). Beside each figure, the
same clients' rate against ``GET /healthz`` (HTTP, auth-free routing, a session and one
``SELECT 1``): the ceiling of any endpoint that touches the database on this machine.

Usage: python benchmarks/queue_claims.py [--jobs 2000] [--postgres URL] [--workers 1,2]"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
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
from tests.service.helpers import SUBMIT, running_service  # noqa: E402

# The load generator is the standard library's keep-alive HTTP client: it measures the
# service, and leaves the 2 cores to it rather than to client-side request machinery.
CLAIMER = """
import http.client, json, sys, urllib.parse
url, wid = urllib.parse.urlsplit(sys.argv[1]), sys.argv[2]
conn = http.client.HTTPConnection(url.hostname, url.port, timeout=60)
body = json.dumps({"worker_id": wid})
headers = {"Authorization": "Bearer wrk-token", "Content-Type": "application/json"}
ids = []
while True:
    conn.request("POST", "/api/v1/worker/claim", body, headers)
    res = conn.getresponse()
    data = res.read()
    if res.status == 204:
        break
    if res.status != 200:
        raise SystemExit(f"claim answered {res.status}: {data[:200]!r}")
    ids.append(json.loads(data)["job_id"])
print(json.dumps(ids))
"""
PINGER = """
import http.client, sys, urllib.parse
url, count = urllib.parse.urlsplit(sys.argv[1]), int(sys.argv[2])
conn = http.client.HTTPConnection(url.hostname, url.port, timeout=60)
for _ in range(count):
    conn.request("GET", "/healthz")
    res = conn.getresponse()
    res.read()
    if res.status != 200:
        raise SystemExit(f"healthz answered {res.status}")
"""


def healthz_rate(url: str, clients: int, requests: int) -> float:
    per_client = max(1, requests // clients)
    started = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", PINGER, url, str(per_client)]) for _ in range(clients)]
    if any(p.wait() for p in procs):
        raise SystemExit("a healthz client failed")
    return per_client * clients / (time.perf_counter() - started)


def fill(url: str, jobs: int) -> None:
    per = 1000
    for start in range(0, jobs, per):
        n = min(per, jobs - start)
        body = {"spec": {"preset": "smoke"}, "sweep": {"seed": list(range(start, start + n))}}
        httpx.post(url + "/api/v1/experiments", json=body, headers=SUBMIT, timeout=600).raise_for_status()


def bench(database_url: str, label: str, jobs: int, claimers: int, workers: int) -> None:
    with tempfile.TemporaryDirectory() as tmp, running_service(database_url, Path(tmp) / "art",
                                                               BEACON_WORKERS=workers) as (url, _):
        fill(url, jobs)
        procs = [subprocess.Popen([sys.executable, "-c", CLAIMER, url, f"c{i}"], stdout=subprocess.PIPE)
                 for i in range(claimers)]
        started = time.perf_counter()
        claimed = []
        for p in procs:
            out, _ = p.communicate()
            claimed += json.loads(out)
        seconds = time.perf_counter() - started
        doubles = len(claimed) - len(set(claimed))
        ceiling = healthz_rate(url, claimers, jobs)
        target = 500 if label == "sqlite" else 2000
        report(
            f"queue_claims_{label}_{claimers}",
            server_processes=workers,
            jobs=jobs,
            claimed=len(claimed),
            double_claims=doubles,
            lost=jobs - len(set(claimed)),
            claims_per_s=len(claimed) / seconds,
            target=target,
            ratio_to_target=len(claimed) / seconds / target,
            healthz_per_s=ceiling,
            claims_per_healthz=len(claimed) / seconds / ceiling,
        )


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--jobs", type=int, default=2000)
    parser.add_argument("--postgres", default=None, help="a database to empty and use (default: a scratch one)")
    parser.add_argument("--workers", default=f"1,{os.cpu_count() or 1}",
                        help="service process counts to measure (BEACON_WORKERS), comma-separated")
    args = parser.parse_args()
    for workers in sorted({int(w) for w in args.workers.split(",")}):
        for claimers in (4, 16):
            with tempfile.TemporaryDirectory() as tmp:
                bench(f"sqlite:///{tmp}/q.db", "sqlite", args.jobs, claimers, workers)
        if postgres_available():
            for claimers in (4, 16):
                with scratch_database("beacon_bench") as url:
                    bench(args.postgres or url, "postgres", args.jobs, claimers, workers)
        else:
            print("[queue_claims_postgres] skipped: PostgreSQL unreachable")


if __name__ == "__main__":
    main()
