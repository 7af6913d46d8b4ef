"""Real service + real worker processes: serving, kill -9 recovery, SIGTERM drain, service restart."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from tests.grouping import require_exact_batching
from tests.service.helpers import (
    SUBMIT,
    free_port,
    running_service,
    service_env,
    wait_for,
    wait_healthy,
)

pytestmark = pytest.mark.slow  # real processes end to end

# fixed placement + a small localizer: a few hundred iterations per second on 2 cores
LONG_SPEC = {"name": "recoverable", "preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 12},
             "training": {"iterations": 3000, "checkpoint_every": 300, "log_every": 50, "snapshot_every": 500}}
SHORT_SPEC = {"name": "short", "preset": "smoke", "training": {"iterations": 100}}
# no training: progress counts trials (600 here, more than the smoke preset's 300 iterations)
SELECTION_SPEC = {"name": "selection", "kind": "beacon-selection", "preset": "smoke",
                  "selection": {"trials": 600, "c_max": 5}}
# a kNN database build of about two minutes on two cores, with no training callback in it
LONG_BUILD_SPEC = {"name": "build", "preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon9"},
                   "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.002, "fingerprint_draws": 4}}}


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process so far (its threads, not its children)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children_cpu() -> float:
    """User + system CPU seconds of this process's children reaped so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'svc.db'}"


def start_worker(url: str, tmp_path, name: str, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, BEACON_TOKEN="wrk-token")
    return subprocess.Popen([sys.executable, "-m", "worker", "serve", "--api", url, "--worker-id", name,
                             "--work-dir", str(tmp_path / name), "--heartbeat", "0.5", *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def submit(url: str, spec: dict) -> int:
    res = httpx.post(url + "/api/v1/experiments", json={"spec": spec}, headers=SUBMIT, timeout=30)
    res.raise_for_status()
    return res.json()["runs"][0]["id"]


def get_run(url: str, run_id: int) -> dict:
    return httpx.get(f"{url}/api/v1/runs/{run_id}", headers=SUBMIT, timeout=30).json()


def has_checkpoint(url: str, run_id: int) -> bool:
    arts = httpx.get(f"{url}/api/v1/runs/{run_id}/artifacts", headers=SUBMIT, timeout=30).json()
    return any(a["name"] == "checkpoint.pt" for a in arts)


def full_history_is_intact(url: str, run_id: int, total: int, every: int) -> None:
    hist = httpx.get(f"{url}/api/v1/runs/{run_id}/history?name=mse&max_points=100000", headers=SUBMIT).json()
    assert hist["mse"]["iteration"] == list(range(every, total + 1, every))  # nothing lost, nothing twice


def test_serve_once_runs_a_job_to_its_artifacts(sqlite_url, tmp_path):
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        run_id = submit(url, SHORT_SPEC)
        worker = start_worker(url, tmp_path, "w-once", "--once")
        assert worker.wait(180) == 0, worker.stderr.read().decode()
        run = get_run(url, run_id)
        assert run["state"] == "succeeded" and run["attempts"] == 1 and run["rmse"] > 0
        names = {a["name"] for a in httpx.get(f"{url}/api/v1/runs/{run_id}/artifacts", headers=SUBMIT).json()}
        assert {"recording.rrd", "result.json"} <= names
        doc = httpx.get(f"{url}/api/v1/runs/{run_id}/artifacts/result.json", headers=SUBMIT).json()
        assert doc["metrics"]["rmse"] == run["rmse"]
        full_history_is_intact(url, run_id, 100, 10)


def test_served_selection_job_reports_progress_the_service_accepts(sqlite_url, tmp_path):
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        run_id = submit(url, SELECTION_SPEC)
        worker = start_worker(url, tmp_path, "w-select", "--once")
        code = worker.wait(180)
        stderr = worker.stderr.read().decode()
        assert code == 0, stderr
        assert "heartbeat" not in stderr  # none refused: the lease was renewed all along
        run = get_run(url, run_id)
        assert run["state"] == "succeeded" and run["progress"] == 1.0 and run["attempts"] == 1


def test_sigterm_during_a_long_build_hands_the_job_back_within_seconds(sqlite_url, tmp_path):
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        run_id = submit(url, LONG_BUILD_SPEC)
        worker = start_worker(url, tmp_path, "w-build", "--grace", "0")
        wait_for(lambda: get_run(url, run_id)["state"] == "running", 120, "the claim")
        before = cpu_seconds(worker.pid)
        worker.send_signal(signal.SIGTERM)
        spent = children_cpu()
        code = worker.wait(600)
        # the worker's CPU time after the signal (its whole life, counted when it is reaped, less
        # what it had spent before): a busy machine slows the wall clock, not the work
        took = children_cpu() - spent - before
        assert code == 0, worker.stderr.read().decode()
        assert took < 15, f"{took:.1f} CPU-s after SIGTERM"  # the build alone is about two CPU-minutes
        run = get_run(url, run_id)
        assert run["state"] == "queued" and not has_checkpoint(url, run_id)  # no state to keep yet


def test_kill9_mid_training_resumes_from_the_checkpoint(sqlite_url, tmp_path):
    from beaconlib.experiments import run_experiment
    from beaconlib.specs import parse_spec

    with running_service(sqlite_url, tmp_path / "art", BEACON_LEASE_SECONDS=3,
                         BEACON_EXPIRY_CHECK_SECONDS=0.5) as (url, _):
        run_id = submit(url, LONG_SPEC)
        first = start_worker(url, tmp_path, "w-doomed")
        wait_for(lambda: has_checkpoint(url, run_id), 240, "a first checkpoint")
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        second = start_worker(url, tmp_path, "w-rescue")
        try:
            run = wait_for(lambda: (r := get_run(url, run_id))["state"] in ("succeeded", "failed") and r, 300,
                           "the run to finish")
        finally:
            second.terminate()
            second.wait(30)
        assert run["state"] == "succeeded" and run["attempts"] == 2
        full_history_is_intact(url, run_id, 3000, 50)
        expected = run_experiment(parse_spec(LONG_SPEC))
        hist = httpx.get(f"{url}/api/v1/runs/{run_id}/history?name=mse&max_points=100000", headers=SUBMIT).json()
        # the doomed worker ran this spec and seed (loose: a last-bit BLAS difference between
        # processes, rare but seen once in CI, grows ~1.2x per step)
        assert hist["mse"]["value"][0] == pytest.approx(expected["history"]["mse"][0], rel=0.05)
        # the resumed run ends where the uninterrupted one does, to that same round-off
        assert run["metrics"]["rmse"] == pytest.approx(expected["metrics"]["rmse"], rel=0.03)
        assert run["metrics"]["max_error"] == pytest.approx(expected["metrics"]["max_error"], rel=0.05)


def test_sigterm_drains_checkpoints_and_hands_back(sqlite_url, tmp_path):
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        run_id = submit(url, LONG_SPEC)
        worker = start_worker(url, tmp_path, "w-drain", "--grace", "0")
        wait_for(lambda: get_run(url, run_id)["progress"] > 0.05, 240, "progress")
        worker.send_signal(signal.SIGTERM)
        assert worker.wait(60) == 0, worker.stderr.read().decode()
        run = get_run(url, run_id)
        assert run["state"] == "queued" and has_checkpoint(url, run_id)
        finisher = start_worker(url, tmp_path, "w-finish", "--once")
        assert finisher.wait(300) == 0, finisher.stderr.read().decode()
        run = get_run(url, run_id)
        assert run["state"] == "succeeded"
        full_history_is_intact(url, run_id, 3000, 50)


def test_worker_survives_a_service_restart(sqlite_url, tmp_path):
    port = free_port()
    env = service_env(sqlite_url, tmp_path / "art", BEACON_PORT=port, BEACON_LEASE_SECONDS=30)

    @contextmanager
    def service():
        proc = subprocess.Popen([sys.executable, "-m", "service", "serve"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            wait_healthy(url, proc)
            yield proc
        finally:
            proc.terminate()
            proc.wait(20)

    url = f"http://127.0.0.1:{port}"
    with service():
        run_id = submit(url, LONG_SPEC)
        worker = start_worker(url, tmp_path, "w-patient")
        wait_for(lambda: get_run(url, run_id)["progress"] > 0.1, 240, "progress")
    time.sleep(2)  # the service is down; the worker keeps training and retries its heartbeats
    try:
        with service():
            run = wait_for(lambda: (r := get_run(url, run_id))["state"] in ("succeeded", "failed") and r, 300,
                           "the run to finish")
            assert run["state"] == "succeeded" and run["attempts"] == 1
            full_history_is_intact(url, run_id, 3000, 50)
    finally:
        worker.terminate()
        worker.wait(30)
    assert json.loads(json.dumps(run))["rmse"] > 0


def test_submit_cli_waits_and_explains_errors(sqlite_url, tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "worker", "submit", *args], capture_output=True, text=True,
                              timeout=300)

    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(SHORT_SPEC))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**SHORT_SPEC, "channels": 0}))
    down = cli(str(spec), "--api", f"http://127.0.0.1:{free_port()}", "--token", "sub-token", "--retry-seconds", "1")
    # a service that is down is said at once, with the command that starts one (issue #23)
    assert down.returncode == 1 and "no Beacon Lab service answers" in down.stderr and "Traceback" not in down.stderr
    assert "beacon-lab up" in down.stderr and down.stderr.count("\n") == 1
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        refused = cli(str(spec), "--api", url, "--token", "wrk-token")
        assert refused.returncode == 3 and "refused" in refused.stderr
        invalid = cli(str(bad), "--api", url, "--token", "sub-token")
        # checked before it is sent: one line naming the file and the field
        assert invalid.returncode == 2 and invalid.stderr.count("\n") == 1
        assert "bad.json: channels: Input should be greater than or equal to 1" in invalid.stderr
        worker = start_worker(url, tmp_path, "w-cli")
        try:
            done = cli(
                str(spec), "--api", url, "--token", "sub-token", "--sweep", "seed=1,2", "--wait", "--poll", "0.5"
            )
        finally:
            worker.terminate()
            worker.wait(30)
        assert done.returncode == 0, done.stderr
        assert done.stdout.count("succeeded") == 2 and "2 run(s) queued" in done.stdout


def test_a_served_sweep_trains_in_groups_and_a_cancelled_member_leaves_the_others_running(sqlite_url, tmp_path):
    require_exact_batching()
    import torch

    from beaconlib.experiments import run_experiment
    from beaconlib.specs import parse_spec

    spec = {**LONG_SPEC, "name": "grouped", "training": {**LONG_SPEC["training"], "iterations": 1500}}
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        exp = httpx.post(url + "/api/v1/experiments", json={"spec": spec, "sweep": {"seed": [0, 1, 2]}},
                         headers=SUBMIT, timeout=30).json()
        run_ids = [r["id"] for r in exp["runs"]]
        worker = start_worker(url, tmp_path, "w-group", "--group", "3", "--once", "--threads", "1")
        wait_for(lambda: all(get_run(url, r)["state"] == "running" and get_run(url, r)["progress"] > 0
                             for r in run_ids), 120, "the group claimed and training")
        httpx.post(f"{url}/api/v1/runs/{run_ids[1]}/cancel", headers=SUBMIT, timeout=30).raise_for_status()
        assert worker.wait(300) == 0
        stderr = worker.stderr.read().decode()
        assert "training as one group" in stderr, stderr
        runs = [get_run(url, r) for r in run_ids]
        assert [r["state"] for r in runs] == ["succeeded", "cancelled", "succeeded"], stderr
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for run in (runs[0], runs[2]):
                doc = httpx.get(f"{url}/api/v1/runs/{run['id']}/artifacts/result.json", headers=SUBMIT).json()
                assert doc["environment"]["group_size"] == 3
                alone = run_experiment(parse_spec(doc["spec"]))
                assert doc["metrics"] == alone["metrics"] and doc["history"] == alone["history"]
        finally:
            torch.set_num_threads(threads)
        full_history_is_intact(url, run_ids[0], 1500, 50)


@pytest.mark.parametrize("planned", [True, False])
def test_the_survey_example_runs_through_the_queue_as_it_runs_locally(sqlite_url, tmp_path, planned):
    """``beacon-worker submit examples/survey_tetam.json`` uploads its folder and map, a worker
    downloads the stored dataset and runs it: the numbers of the same spec run locally; and
    so without its floor plan (``map=none``: the service's frame of the survey's extent)."""
    from beaconlib.experiments import run_experiment
    from beaconlib.specs import parse_spec

    root = Path(__file__).resolve().parents[2]
    methods = "survey.methods=[\"knn\",\"ranging\"]"
    unplanned = [] if planned else ["--set", "map=none"]
    with running_service(sqlite_url, tmp_path / "art") as (url, _):
        env = dict(os.environ, BEACON_TOKEN=SUBMIT["Authorization"].split()[1])
        sent = subprocess.run(
            [
                sys.executable,
                "-m",
                "worker",
                "submit",
                "examples/survey_tetam.json",
                "--api",
                url,
                "--set",
                methods,
                *unplanned,
            ],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert sent.returncode == 0, sent.stderr
        assert "uploaded survey examples/data/tetam" in sent.stderr
        worker = start_worker(url, tmp_path, "w-survey", "--once")
        assert worker.wait(600) == 0, worker.stderr.read().decode()
        [run] = httpx.get(url + "/api/v1/runs", headers=SUBMIT, timeout=30).json()["items"]
        assert run["state"] == "succeeded", run
        doc = httpx.get(f"{url}/api/v1/runs/{run['id']}/artifacts/result.json", headers=SUBMIT, timeout=30).json()
        png = httpx.get(f"{url}/api/v1/runs/{run['id']}/error-map?format=png", headers=SUBMIT, timeout=60)
        assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    data = json.loads((root / "examples" / "survey_tetam.json").read_text())
    examples = root / "examples"  # the example names its files relative to its folder
    data["map"] = str(examples / data["map"]) if planned else "none"
    data["survey"] = {**data["survey"], "dataset": str(examples / data["survey"]["dataset"]),
                      "methods": ["knn", "ranging"]}
    local = run_experiment(parse_spec(data))
    assert doc["survey"]["methods"] == local["survey"]["methods"]
    assert doc["survey"]["fit"] == local["survey"]["fit"]
