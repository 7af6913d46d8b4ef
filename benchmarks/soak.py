"""Soak: many workers, many short jobs, PostgreSQL behind two service processes, and a
worker killed with SIGKILL every few seconds (and a new one started in its place).

Checked at the end, from the database (over the API) and from the service's own event log
(``beacon-service serve --json``: one ``job.claimed`` / ``job.completed`` line per committed
claim and completion): every job succeeded, and was completed exactly once; its attempts are
the claims the log shows; every run's metric series is exactly its iterations (no point lost
or stored twice); nothing is left queued or running. Printed: jobs/minute over the whole
soak, and the claim latency p50/p99 as the workers saw it (each worker process here is the
real ``beacon-worker serve`` with its claim call timed, see ``worker`` below).

Usage: python benchmarks/soak.py [--workers 16] [--jobs 1000] [--kill-every 5] [--postgres URL]
(tests/test_soak.py runs a short one: 4 workers, 48 jobs, 3 kills)."""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# the smallest real job: a fixed grid of beacons (no placement to learn), 20 iterations with
# every metric logged every 2, one evaluation draw (about a second on one busy core)
SPEC = {"name": "soak", "preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 12},
        "training": {"iterations": 20, "log_every": 2, "checkpoint_every": 10}, "evaluation": {"draws": 1}}
CLAIM_LOG = "claims.txt"


def worker(argv: list[str]) -> None:
    """``beacon-worker serve ARGV``, with each claim's wall time appended (ms) to
    ``$SOAK_CLAIM_LOG``: the real worker, its claim call measured where it is made."""
    import worker.threads  # noqa: F401  (first: the thread pool before torch loads)
    from worker import cli, client

    claim_group = client.ServiceClient.claim_group
    out = open(os.environ["SOAK_CLAIM_LOG"], "a", buffering=1)  # noqa: SIM115  (a line at a time: SIGKILL loses at most one)

    def timed(self, *args, **kwargs):
        started = time.perf_counter()
        try:
            return claim_group(self, *args, **kwargs)
        finally:
            out.write(f"{(time.perf_counter() - started) * 1000:.3f}\n")

    client.ServiceClient.claim_group = timed
    sys.argv = ["beacon-worker", "serve", *argv]
    cli.main()


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))]


class Workers:
    """The worker processes: started, killed, replaced."""

    def __init__(self, url: str, folder: Path, token: str, threads: int):
        self.url, self.folder, self.token, self.threads = url, folder, token, threads
        self.procs: dict[str, subprocess.Popen] = {}
        self.started = 0

    def start(self) -> str:
        name = f"soak-{self.started:04d}"
        self.started += 1
        env = dict(os.environ, BEACON_TOKEN=self.token, SOAK_CLAIM_LOG=str(self.folder / CLAIM_LOG),
                   OMP_NUM_THREADS=str(self.threads))
        with open(self.folder / f"{name}.log", "ab") as log:
            self.procs[name] = subprocess.Popen(
                [sys.executable, __file__, "worker", "--api", self.url, "--worker-id", name, "--work-dir",
                 str(self.folder / name), "--threads", str(self.threads), "--heartbeat", "1", "--group", "1",
                 "--grace", "0"], env=env, stdout=log, stderr=log, cwd=ROOT)
        return name

    def kill(self, name: str) -> None:
        proc = self.procs.pop(name)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)

    def stop(self) -> None:
        for proc in self.procs.values():
            proc.terminate()
        for proc in self.procs.values():
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        self.procs.clear()


def events(path: Path) -> list[dict]:
    out = []
    for line in path.read_text(errors="replace").splitlines():
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def soak(database_url: str, *, workers: int = 16, jobs: int = 1000, kill_every: float = 5.0,
         service_processes: int = 2, lease_seconds: float = 15.0, max_attempts: int = 10, threads: int = 1,
         timeout: float = 3600.0, seed: int = 0, folder: Path | None = None, max_kills: int | None = None,
         log=print) -> dict:
    """Run a soak on ``database_url`` (an empty database, migrated here) and check it; the
    figures and what was checked. Raises AssertionError on the first broken promise.
    ``max_kills``: stop killing after that many (a short soak that must end on a busy machine)."""
    import httpx

    from tests.service.helpers import SUBMIT, free_port, service_env, wait_healthy

    folder = Path(folder or tempfile.mkdtemp(prefix="beacon-soak-"))
    folder.mkdir(parents=True, exist_ok=True)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = service_env(database_url, folder / "artifacts", BEACON_PORT=port, BEACON_WORKERS=service_processes,
                      BEACON_LEASE_SECONDS=lease_seconds, BEACON_EXPIRY_CHECK_SECONDS=0.5,
                      BEACON_MAX_ATTEMPTS=max_attempts)
    service_log = folder / "service.log"
    rng = random.Random(seed)
    with open(service_log, "ab") as out:
        service = subprocess.Popen([sys.executable, "-m", "service", "serve", "--json"], env=env,
                                   stdout=out, stderr=out, cwd=ROOT)
    pool = Workers(url, folder, "wrk-token", threads)
    http = httpx.Client(base_url=url, headers=SUBMIT, timeout=60)
    try:
        wait_healthy(url, service, timeout=600)  # a busy machine starts slowly
        run_ids: list[int] = []
        for first in range(0, jobs, 100):  # sweeps of up to 100 seeds: one submission each
            seeds = list(range(first, min(jobs, first + 100)))
            res = http.post("/api/v1/experiments", json={"spec": SPEC, "sweep": {"seed": seeds}})
            res.raise_for_status()
            run_ids += [r["id"] for r in res.json()["runs"]]
        for _ in range(workers):
            pool.start()
        started = time.monotonic()
        kills = 0
        next_kill = started + kill_every
        done, reported = 0, started
        while True:
            now = time.monotonic()
            if now - started > timeout:
                raise AssertionError(f"soak not done after {timeout:.0f} s: {done} of {jobs} finished")
            running = http.get("/api/v1/runs", params={"state": "running", "limit": 500}).json()
            queued = http.get("/api/v1/runs", params={"state": "queued", "limit": 1}).json()
            done = jobs - running["total"] - queued["total"]
            if now - reported >= 60:
                reported = now
                log(f"[soak] {now - started:.0f} s: {done} of {jobs} done, {running['total']} running, {kills} kills")
            if not running["total"] and not queued["total"]:
                break
            if now >= next_kill and running["items"] and (max_kills is None or kills < max_kills):
                # the worker of a running job (none killed while no job runs: a worker still
                # starting is no test of the queue)
                owner = http.get(f"/api/v1/runs/{rng.choice(running['items'])['id']}").json().get("worker")
                if owner in pool.procs:
                    pool.kill(owner)
                    pool.start()
                    kills += 1
                    next_kill = now + kill_every
            time.sleep(0.5)
        elapsed = time.monotonic() - started
        pool.stop()
        runs = {}
        for first in range(0, len(run_ids), 200):
            page = http.get("/api/v1/runs", params={"limit": 200, "offset": first, "order_by": "id"}).json()["items"]
            runs.update({r["id"]: r for r in page})
        histories = {r: http.get(f"/api/v1/runs/{r}/history", params={"max_points": 100000}).json()
                     for r in run_ids}
    finally:
        pool.stop()
        http.close()
        service.terminate()
        try:
            service.wait(30)
        except subprocess.TimeoutExpired:
            service.kill()
    # -- the promises --------------------------------------------------------------------------
    states = Counter(r["state"] for r in runs.values())
    assert len(runs) == jobs and states == {"succeeded": jobs}, f"states: {dict(states)}"  # none stuck or failed
    log_events = events(service_log)
    completed = Counter(e["run_id"] for e in log_events if e.get("event") == "job.completed")
    claimed = Counter(e["run_id"] for e in log_events if e.get("event") == "job.claimed")
    twice = {r: n for r, n in completed.items() if n != 1}
    assert set(completed) == set(run_ids) and not twice, f"completed more than once or never: {twice}"
    wrong = {r: (claimed[r], runs[r]["attempts"]) for r in run_ids if claimed[r] != runs[r]["attempts"]}
    assert not wrong, f"attempts that are not the claims the log shows (claims, attempts): {wrong}"
    expected = list(range(SPEC["training"]["log_every"], SPEC["training"]["iterations"] + 1,
                          SPEC["training"]["log_every"]))
    series = 0
    for r, history in histories.items():
        assert history and all(s["iteration"] == expected for s in history.values()), f"run {r}: {history}"
        series += len(history)
    attempts = Counter(runs[r]["attempts"] for r in run_ids)
    claims = [float(line) for line in (folder / CLAIM_LOG).read_text().split()]
    figures = {
        "workers": workers,
        "jobs": jobs,
        "service_processes": service_processes,
        "kills": kills,
        "seconds": round(elapsed, 1),
        "jobs_per_minute": round(jobs / elapsed * 60, 1),
        "claims": len(claims),
        "claim_p50_ms": round(percentile(claims, 50), 2),
        "claim_p99_ms": round(percentile(claims, 99), 2),
        "attempts": dict(sorted(attempts.items())),
        "metric_series": series,
        "metric_points": series * len(expected),
        "folder": str(folder),
    }
    log(f"[soak] {json.dumps(figures)}")
    return figures


def job_alone_seconds(repeats: int = 3) -> float:
    """The soak's job run in this process on one thread (after a first, warm-up run): the
    median seconds, the reference for jobs/minute."""
    import torch

    from beaconlib import parse_spec
    from beaconlib.experiments import run_experiment

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run_experiment(parse_spec(SPEC))
        times = []
        for seed in range(repeats):
            started = time.perf_counter()
            run_experiment(parse_spec({**SPEC, "seed": seed}))
            times.append(time.perf_counter() - started)
    finally:
        torch.set_num_threads(threads)
    return sorted(times)[len(times) // 2]


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "worker":
        worker(sys.argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=16)
    parser.add_argument("--jobs", type=int, default=1000)
    parser.add_argument("--kill-every", type=float, default=5.0, help="seconds between SIGKILLs")
    parser.add_argument("--max-kills", type=int, default=None, help="stop killing after this many (default: never)")
    parser.add_argument("--service-processes", type=int, default=2)
    parser.add_argument("--lease-seconds", type=float, default=15.0)
    parser.add_argument("--postgres", default=None, help="an empty database to use (default: a scratch one)")
    parser.add_argument("--timeout", type=float, default=3600.0, help="seconds before the soak counts as stuck")
    parser.add_argument("--out", type=Path, default=None, help="write the figures here as JSON")
    args = parser.parse_args()
    # SIGTERM (timeout, a kill by pid) as an exit: the finally blocks stop the workers and the service
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    from tests.conftest import postgres_available, scratch_database

    if args.postgres is None and not postgres_available():
        print("[soak] skipped: PostgreSQL at 127.0.0.1:5432 unreachable")
        return
    load = os.getloadavg()
    alone = job_alone_seconds()
    with scratch_database("beacon_soak") if args.postgres is None else _given(args.postgres) as url:
        figures = soak(url, workers=args.workers, jobs=args.jobs, kill_every=args.kill_every,
                       service_processes=args.service_processes, lease_seconds=args.lease_seconds,
                       timeout=args.timeout, max_kills=args.max_kills, log=lambda line: print(line, flush=True))
    # the reference: the job run alone in one process on one thread, every CPU doing one at a time
    cpus = len(os.sched_getaffinity(0))
    figures["job_alone_seconds"] = round(alone, 3)
    figures["ideal_jobs_per_minute"] = round(cpus * 60 / alone, 1)
    figures["ratio_to_ideal"] = round(figures["jobs_per_minute"] / figures["ideal_jobs_per_minute"], 3)
    print(f"[soak] reference: the job alone {alone:.2f} s on one thread, {cpus} CPUs -> "
          f"{figures['ideal_jobs_per_minute']} jobs/min ideal; measured {figures['jobs_per_minute']} "
          f"({figures['ratio_to_ideal']:.2f}x)")
    figures["load_before"] = [round(x, 2) for x in load]
    figures["load_after"] = [round(x, 2) for x in os.getloadavg()]
    print(f"[soak] load average before {figures['load_before']}, after {figures['load_after']}")
    if args.out:
        args.out.write_text(json.dumps(figures, indent=1) + "\n")


class _given:
    def __init__(self, url):
        self.url = url

    def __enter__(self):
        return self.url

    def __exit__(self, *exc):
        return False


if __name__ == "__main__":
    main()
