"""The service, its workers and PostgreSQL on hosts with their own addresses (network
namespaces joined by veth links, ``tests/hosts.py``): the service bound to its host's
address, PostgreSQL (a private server, so it can be restarted) reached over the network, and
three worker hosts. A worker's link is cut mid-run; PostgreSQL and the service are restarted
under load. Real processes; skipped, with the reason, where namespaces cannot be made."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from service.migrate import upgrade
from tests.hosts import hosts, namespaces_unavailable, postgres_bin, private_postgres
from tests.service.helpers import SUBMIT, TOKENS, stop_processes, wait_for

pytestmark = pytest.mark.slow  # real processes on a real (virtual) network
ROOT = Path(__file__).resolve().parents[1]
PORT = 8000  # every host has its own address: the service takes the usual port
# fixed placement + a small localizer: a few hundred iterations per second on 2 cores
SPEC = {"name": "networked", "preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 12},
        "training": {"iterations": 2000, "checkpoint_every": 200, "log_every": 50, "snapshot_every": 500}}
WORKERS = ("w1", "w2", "w3")


@pytest.fixture(scope="module")
def network():
    """(the database host's address, {service, w1, w2, w3: Host}, the private PostgreSQL)."""
    why = namespaces_unavailable()
    if why is not None:
        pytest.skip(f"network namespaces cannot be made here: {why}")
    if postgres_bin() is None:
        reason = "no PostgreSQL server binaries (/usr/lib/postgresql/*/bin) for a private server"
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    with hosts(["service", *WORKERS]) as (db_host, machines):
        with private_postgres(db_host, db_host.rsplit(".", 1)[0]) as pg:
            yield db_host, machines, pg


class Deployment:
    """The service on its host and a worker on each worker host, logging to files."""

    def __init__(self, network, folder: Path, database_url: str, lease_seconds: float):
        self.db_host, self.machines, self.pg = network
        self.folder, self.database_url, self.lease_seconds = folder, database_url, lease_seconds
        self.url = f"http://{self.machines['service'].address}:{PORT}"
        self.service: subprocess.Popen | None = None
        self.services = 0
        self.workers: dict[str, subprocess.Popen] = {}

    def start_service(self) -> None:
        self.services += 1
        env = dict(
            os.environ,
            BEACON_DATABASE_URL=self.database_url,
            BEACON_ARTIFACT_DIR=str(self.folder / "art"),
            BEACON_TOKENS=json.dumps(TOKENS),
            BEACON_HOST=self.machines["service"].address,
            BEACON_PORT=str(PORT),
            BEACON_LEASE_SECONDS=str(self.lease_seconds),
            BEACON_EXPIRY_CHECK_SECONDS="0.5",
        )
        with open(self.folder / f"service-{self.services}.log", "ab") as log:
            self.service = subprocess.Popen(self.machines["service"].command(
                [sys.executable, "-m", "service", "serve", "--json"]), env=env, stdout=log, stderr=log, cwd=ROOT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert self.service.poll() is None, self.log("service")
            try:
                if httpx.get(self.url + "/healthz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise TimeoutError("the service did not answer on its host's address\n" + self.log("service"))

    def stop_service(self) -> None:
        self.service.terminate()
        self.service.wait(30)

    def start_workers(self) -> None:
        env = dict(os.environ, BEACON_TOKEN="wrk-token")
        for name in WORKERS:
            with open(self.folder / f"{name}.log", "ab") as log:
                self.workers[name] = subprocess.Popen(self.machines[name].command(
                    [sys.executable, "-m", "worker", "serve", "--api", self.url, "--worker-id", name, "--work-dir",
                     str(self.folder / name), "--heartbeat", "0.5", "--threads", "1", "--group", "1"]),
                    env=env, stdout=log, stderr=log, cwd=ROOT)

    def stop(self) -> None:
        stop_processes(*self.workers.values(), grace=60)
        if self.service is not None and self.service.poll() is None:
            self.stop_service()

    def log(self, name: str) -> str:
        return "\n".join(p.read_text(errors="replace")[-5000:] for p in sorted(self.folder.glob(f"{name}*.log")))

    def events(self) -> list[dict]:
        """Every service's event log, in order (JSON lines)."""
        return [json.loads(line) for p in sorted(self.folder.glob("service-*.log"))
                for line in p.read_text(errors="replace").splitlines() if line.startswith("{")]

    def run(self, run_id: int) -> dict:
        return httpx.get(f"{self.url}/api/v1/runs/{run_id}", headers=SUBMIT, timeout=30).json()

    def submit(self, spec: dict, sweep: dict | None = None) -> list[int]:
        res = httpx.post(self.url + "/api/v1/experiments", json={"spec": spec, **({"sweep": sweep} if sweep else {})},
                         headers=SUBMIT, timeout=30)
        res.raise_for_status()
        return [r["id"] for r in res.json()["runs"]]

    def history(self, run_id: int) -> dict:
        return httpx.get(f"{self.url}/api/v1/runs/{run_id}/history", params={"max_points": 100000},
                         headers=SUBMIT, timeout=30).json()

    def history_is_intact(self, run_id: int, total: int, every: int) -> None:
        hist = httpx.get(f"{self.url}/api/v1/runs/{run_id}/history", params={"name": "mse", "max_points": 100000},
                         headers=SUBMIT, timeout=30).json()
        assert hist["mse"]["iteration"] == list(range(every, total + 1, every)), run_id  # none lost, none twice


@contextmanager
def deployment(network, tmp_path, lease_seconds: float):
    db_host, machines, pg = network
    name = f"beacon_{tmp_path.name[-20:].replace('-', '_')}"
    subprocess.run(["psql", "-h", db_host, "-p", str(pg.port), "-U", "postgres", "-d", "beacon", "-c",
                    f'CREATE DATABASE "{name}"'], check=True, capture_output=True, timeout=60)
    url = pg.url.rsplit("/", 1)[0] + "/" + name
    upgrade(url)  # over the link, from the root namespace
    d = Deployment(network, tmp_path, url, lease_seconds)
    try:
        d.start_service()
        d.start_workers()
        yield d
    finally:
        d.stop()


def service_is_on_its_hosts_address_only(d: Deployment) -> None:
    listening = subprocess.run(d.machines["service"].command(["ss", "-ltnH"]), capture_output=True, text=True)
    if listening.returncode == 0:
        assert f"{d.machines['service'].address}:{PORT}" in listening.stdout, listening.stdout
    # from a worker host, over its link, the address answers; its own loopback is not the service's
    probe = [sys.executable, "-c", "import httpx,sys; print(httpx.get(sys.argv[1], timeout=5).status_code)"]
    seen = subprocess.run(d.machines["w1"].command([*probe, d.url + "/healthz"]), capture_output=True,
                          text=True, timeout=60)
    assert seen.stdout.strip() == "200", seen.stderr
    local = subprocess.run(d.machines["w1"].command([*probe, f"http://127.0.0.1:{PORT}/healthz"]),
                           capture_output=True, text=True, timeout=60)
    assert local.returncode != 0 and "ConnectError" in local.stderr


def test_a_cut_worker_loses_its_job_to_another_and_writes_nothing_when_its_link_returns(network, tmp_path):
    # a lease that outlasts a busy machine's pauses in heartbeating (seen: 10 s at load 20),
    # so the only expiry is the cut's
    with deployment(network, tmp_path, lease_seconds=20) as d:
        service_is_on_its_hosts_address_only(d)
        logs = lambda: "\n".join(d.log(n) for n in ("service", *WORKERS))  # noqa: E731
        [run_id] = d.submit(SPEC)
        holder = wait_for(lambda: (r := d.run(run_id))["state"] == "running" and r["worker"], 120, "a claim", logs)
        arts = lambda: {a["name"] for a in httpx.get(f"{d.url}/api/v1/runs/{run_id}/artifacts",  # noqa: E731
                                                     headers=SUBMIT, timeout=30).json()}
        wait_for(lambda: "checkpoint.pt" in arts(), 180, "a first checkpoint", logs)
        d.machines[holder].cut()
        cut_at = len(d.events())
        try:
            rescuer = wait_for(lambda: (r := d.run(run_id))["state"] == "running" and r["worker"] not in (None, holder)
                               and r["worker"], 120, "another worker to take the job over", logs)
            wait_for(lambda: d.run(run_id)["progress"] > 0.1, 120, "the rescuer to train on", logs)
        finally:
            d.machines[holder].mend()
        # the cut worker's next call reaches the service and is told its lease is gone
        wait_for(lambda: "lease lost" in d.log(holder), 120, f"{holder} to find its lease gone", logs)
        run = wait_for(lambda: (r := d.run(run_id))["state"] in ("succeeded", "failed") and r, 300, "the run", logs)
        assert run["state"] == "succeeded" and run["attempts"] == 2, run
        doc = httpx.get(f"{d.url}/api/v1/runs/{run_id}/artifacts/result.json", headers=SUBMIT, timeout=30).json()
        assert doc["environment"].get("resumed_from_checkpoint"), doc["environment"]  # not started over
        d.history_is_intact(run_id, 2000, 50)
        events = d.events()
        claims = [e["worker_id"] for e in events if e["event"] == "job.claimed"]
        assert claims == [holder, rescuer], claims
        # after the cut, nothing from the cut worker was accepted: no completion, failure,
        # release or claim of its
        late = [e for e in events[cut_at:] if e.get("worker_id") == holder and e["event"] != "job.requeued"]
        assert late == [], late
        [done] = [e for e in events if e["event"] == "job.completed"]
        assert done["worker_id"] == rescuer
        assert f"job {run_id} finished: succeeded" not in d.log(holder)


def test_postgresql_and_the_service_restart_under_load_and_nothing_acknowledged_is_lost(network, tmp_path):
    # leases long enough to outlast both restarts (a busy machine starts the service slowly):
    # the workers must get through by retrying, not by another attempt
    with deployment(network, tmp_path, lease_seconds=120) as d:
        logs = lambda: "\n".join(d.log(n) for n in ("service", *WORKERS)) + d.pg.data.parent.joinpath(  # noqa: E731
            "postgres.log").read_text(errors="replace")[-3000:]
        run_ids = d.submit(SPEC, {"seed": [0, 1, 2]})  # one per worker
        runs = lambda: [d.run(r) for r in run_ids]  # noqa: E731
        wait_for(lambda: all(r["state"] == "running" and r["progress"] > 0.05 for r in runs()), 180,
                 "the three runs training", logs)
        acknowledged = {r: d.history(r) for r in run_ids}  # the points the service has stored
        d.pg.restart()  # every connection of the service cut, the server away for a moment
        wait_for(lambda: all(r["state"] == "succeeded" or r["progress"] > 0.5 for r in runs()), 300,
                 "training on after the database restart", logs)
        d.stop_service()
        time.sleep(1)  # the workers keep training and retry their calls meanwhile
        d.start_service()
        final = wait_for(lambda: (rs := runs()) and all(r["state"] in ("succeeded", "failed") for r in rs) and rs,
                         300, "every run", logs)
        assert [r["state"] for r in final] == ["succeeded"] * 3, [(r["id"], r["state"], r["error"]) for r in final]
        assert [r["attempts"] for r in final] == [1, 1, 1]  # nobody lost a lease: they retried
        for r in run_ids:
            d.history_is_intact(r, 2000, 50)
            after = d.history(r)
            for name, series in acknowledged[r].items():  # what was stored before the restarts is still there
                n = len(series["iteration"])
                assert after[name]["iteration"][:n] == series["iteration"], name
                assert after[name]["value"][:n] == series["value"], name
        completed = Counter(e["run_id"] for e in d.events() if e["event"] == "job.completed")
        assert completed == Counter({r: 1 for r in run_ids}), completed  # each once, though both restarted
