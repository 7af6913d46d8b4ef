"""``beacon-lab slurm``: the sbatch script it writes, and workers it launches on a real
single-node Slurm (``tests/worker/slurm_cluster.py``: munged, slurmctld and slurmd on
localhost) doing the service's jobs, handing a job back on ``scancel`` and at the time limit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.service.helpers import SUBMIT, running_service, wait_for
from tests.worker.slurm_cluster import missing_programs, slurm_cluster
from worker.slurm import LaunchError, SlurmLaunch, check_token_file, time_limit_seconds

BIN = Path(sys.executable).parent
# fixed placement + a small localizer: a few hundred iterations per second on 2 cores
LONG_SPEC = {"name": "recoverable", "preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 12},
             "training": {"iterations": 3000, "checkpoint_every": 300, "log_every": 50, "snapshot_every": 500}}
SHORT_SPEC = {"name": "short", "preset": "smoke", "training": {"iterations": 40, "log_every": 10},
              "evaluation": {"draws": 1}}


def lab(*args: str, env: dict | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "beacon-lab"), *args], capture_output=True, text=True, timeout=120,
                          env=env, cwd=cwd)


def token_file(folder: Path, token: str = "wrk-token", mode: int = 0o600) -> Path:
    path = folder / "worker.token"
    path.write_text(token + "\n")
    path.chmod(mode)
    return path


# -- the script ---------------------------------------------------------------------------------
@pytest.mark.parametrize("value,seconds", [("90", 5400), ("5:30", 330), ("1:00:00", 3600), ("2-00:00:00", 172800),
                                           ("1-12", 129600), ("1-00:30", 88200)])
def test_slurm_time_limits_read_as_slurm_reads_them(value, seconds):
    assert time_limit_seconds(value) == seconds


@pytest.mark.parametrize("value", ["", "1h", "0", "1:2:3:4", "-5"])
def test_a_time_limit_slurm_would_not_read_is_refused(value):
    with pytest.raises(LaunchError, match="--time"):
        time_limit_seconds(value)


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_the_script_runs_one_worker_per_array_task_and_reads_the_token_from_its_file(tmp_path):
    launch = SlurmLaunch(api="http://10.0.0.1:8000", token_file=tmp_path / "tok", count=3, partition="gpu", gpus=2,
                         threads=6, time_limit="12:00:00", signal_lead=300, log_dir=tmp_path / "logs",
                         sbatch_args=["--account=lab"])
    script = launch.script()
    directives = [line.removeprefix("#SBATCH ") for line in script.splitlines() if line.startswith("#SBATCH")]
    assert directives == ["--job-name=beacon-worker", "--array=0-2", "--ntasks=1", "--cpus-per-task=6",
                          "--time=12:00:00", "--signal=B:TERM@300", f"--output={tmp_path / 'logs'}/%x-%A_%a.log",
                          "--partition=gpu", "--gres=gpu:2", "--account=lab"]
    assert f'BEACON_TOKEN="$(cat {tmp_path / "tok"})"' in script
    serve = script[script.index("exec "):]
    assert "--api http://10.0.0.1:8000 --threads 6 --grace 150 --device cuda" in serve
    assert '--worker-id "slurm-${SLURM_ARRAY_JOB_ID}-${SLURM_ARRAY_TASK_ID}"' in serve
    assert "--token" not in serve  # never on a command line
    # the script is valid bash
    check = subprocess.run(["bash", "-n"], input=script, capture_output=True, text=True)
    assert check.returncode == 0, check.stderr


def test_a_cpu_launch_names_no_gpus_and_no_device(tmp_path):
    script = SlurmLaunch(api="http://h:1", token_file=tmp_path / "t").script()
    assert "--gres" not in script and "--device" not in script and "--partition" not in script
    assert "--array=0-0" in script and "--signal=B:TERM@120" in script


@pytest.mark.slow  # starts a process (docs/testing.md)
@pytest.mark.parametrize("change,needle", [
    ({"signal_lead": 3600}, "--signal-lead 3600"),
    ({"count": 0}, "--count 0"),
    ({"api": "10.0.0.1:8000"}, "--api"),
    ({"sbatch_args": ["account=lab"]}, "--sbatch-arg"),
    ({"sbatch_args": ["--account=lab\nrm -rf /"]}, "--sbatch-arg"),
    ({"name": "w\ntouch /tmp/pwned"}, "--name"),
    ({"partition": "gpu\rtouch /tmp/pwned"}, "--partition"),
    ({"log_dir": Path("logs\ntouch /tmp/pwned")}, "--log-dir"),
    ({"time_limit": "60\n"}, "--time"),
])
def test_launches_that_cannot_work_are_refused_naming_the_option(tmp_path, change, needle):
    launch = SlurmLaunch(**{"api": "http://h:1", "token_file": tmp_path / "t", "time_limit": "60", **change})
    with pytest.raises(LaunchError, match=needle):
        launch.script()


def test_a_token_file_others_can_read_is_refused(tmp_path):
    with pytest.raises(LaunchError, match="readable by others"):
        check_token_file(token_file(tmp_path, mode=0o644))
    with pytest.raises(LaunchError, match="cannot be read"):
        check_token_file(tmp_path / "nowhere")
    assert check_token_file(token_file(tmp_path)) == (tmp_path / "worker.token").resolve()


def test_a_token_file_that_is_not_a_regular_file_is_refused_at_once(tmp_path):
    fifo = tmp_path / "token.fifo"
    os.mkfifo(fifo, 0o600)  # reading it would wait for a writer forever
    with pytest.raises(LaunchError, match="not a regular file"):
        check_token_file(fifo)
    with pytest.raises(LaunchError, match="not a regular file"):
        check_token_file(tmp_path)  # a folder


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_dry_run_prints_the_script_and_submits_nothing(tmp_path):
    env = {**os.environ, "BEACON_HOME": str(tmp_path / "home"), "BEACON_TOKEN": "wrk-token", "PATH": "/usr/bin:/bin"}
    res = lab("slurm", "--api", "http://10.0.0.1:8000", "--count", "2", "--time", "30", "--signal-lead", "60",
              "--dry-run", env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("#!/bin/bash\n") and "#SBATCH --array=0-1" in res.stdout
    assert "wrk-token" not in res.stdout  # the token is in no script
    assert not (tmp_path / "home").exists()  # nothing written


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_the_cli_explains_a_bad_launch_in_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "BEACON_TOKEN"}
    env["BEACON_HOME"] = str(tmp_path / "home")
    no_token = lab("slurm", "--api", "http://h:1", env=env)
    assert no_token.returncode == 2 and "--token-file" in no_token.stderr and no_token.stderr.count("\n") == 1
    too_long = lab("slurm", "--api", "http://h:1", "--time", "1", "--signal-lead", "90", "--token-file",
                   str(token_file(tmp_path)), "--dry-run", env=env)
    assert too_long.returncode == 2 and "--signal-lead 90" in too_long.stderr and "Traceback" not in too_long.stderr
    no_sbatch = lab("slurm", "--api", "http://h:1", "--token-file", str(token_file(tmp_path)),
                    env={**env, "PATH": str(tmp_path)})
    assert no_sbatch.returncode == 2 and "sbatch not found" in no_sbatch.stderr


# -- a real Slurm -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    missing = missing_programs()
    if missing:
        reason = f"Slurm is not installed (no {', '.join(missing)}; apt-get install slurm-wlm munge)"
        if os.environ.get("CI") == "true":
            pytest.fail(reason + ": CI installs them (.ci/run)")
        pytest.skip(reason)
    with slurm_cluster(tmp_path_factory.mktemp("slurm"), kill_wait=20) as cluster:
        yield cluster


def submit(url: str, spec: dict, sweep: dict | None = None) -> list[int]:
    body = {"spec": spec, **({"sweep": sweep} if sweep else {})}
    res = httpx.post(url + "/api/v1/experiments", json=body, headers=SUBMIT, timeout=30)
    res.raise_for_status()
    return [r["id"] for r in res.json()["runs"]]


def get_run(url: str, run_id: int) -> dict:
    return httpx.get(f"{url}/api/v1/runs/{run_id}", headers=SUBMIT, timeout=30).json()


def artifacts(url: str, run_id: int) -> set[str]:
    return {a["name"] for a in httpx.get(f"{url}/api/v1/runs/{run_id}/artifacts", headers=SUBMIT, timeout=30).json()}


def launch(slurm, url: str, tmp_path: Path, *args: str) -> str:
    """``beacon-lab slurm`` against the test cluster; the array's job id."""
    res = lab("slurm", "--api", url, "--token-file", str(token_file(tmp_path)), "--partition", slurm.partition,
              "--log-dir", str(tmp_path / "logs"), *args, env={**slurm.env, "BEACON_HOME": str(tmp_path / "home")})
    assert res.returncode == 0, res.stderr
    return res.stdout.split("submitted job array ")[1].split(":")[0]


def worker_logs(tmp_path: Path) -> str:
    return "\n".join(f"== {p.name}\n{p.read_text(errors='replace')[-4000:]}"
                     for p in sorted((tmp_path / "logs").glob("*.log")))


def ended(slurm, job_id: str) -> dict[str, str]:
    """The array's tasks once none is pending or running (else {})."""
    tasks = {k: v for k, v in slurm.jobs().items() if k.split("_")[0] == job_id}
    return tasks if tasks and not {"PENDING", "RUNNING", "COMPLETING", "CONFIGURING"} & set(tasks.values()) else {}


def history_is_intact(url: str, run_id: int, total: int, every: int) -> None:
    hist = httpx.get(f"{url}/api/v1/runs/{run_id}/history?name=mse&max_points=100000", headers=SUBMIT).json()
    assert hist["mse"]["iteration"] == list(range(every, total + 1, every))  # nothing lost, nothing twice


@pytest.mark.slow
def test_slurm_launched_workers_do_the_services_jobs(slurm, tmp_path):
    with running_service(f"sqlite:///{tmp_path / 'svc.db'}", tmp_path / "art") as (url, _):
        run_ids = submit(url, SHORT_SPEC, {"seed": [0, 1, 2, 3]})
        job_id = launch(slurm, url, tmp_path, "--count", "2", "--threads", "1", "--time", "10", "--group", "1")
        logs = lambda: worker_logs(tmp_path) + slurm.log()  # noqa: E731
        wait_for(lambda: all(get_run(url, r)["state"] == "succeeded" for r in run_ids), 240, "the four runs", logs)
        runs = [get_run(url, r) for r in run_ids]
        assert {r["attempts"] for r in runs} == {1}
        # every run claimed and finished by one of the array's workers (their logs, as Slurm kept them)
        task_logs = [(tmp_path / "logs" / f"beacon-worker-{job_id}_{i}.log").read_text() for i in (0, 1)]
        for r in run_ids:
            assert sum(f"run {r}, short" in text for text in task_logs) == 1, task_logs
        assert sum(text.count("finished: succeeded") for text in task_logs) == 4, task_logs
        assert all({"result.json", "recording.rrd"} <= artifacts(url, r) for r in run_ids)
        assert {f"{job_id}_0", f"{job_id}_1"} <= set(slurm.jobs())
        slurm.run("scancel", job_id)
        tasks = wait_for(lambda: ended(slurm, job_id), 60, "the workers to stop", logs)
        assert set(tasks.values()) == {"CANCELLED"}, tasks
    log_text = worker_logs(tmp_path)
    assert "wrk-token" not in log_text and "Traceback" not in log_text, log_text


@pytest.mark.slow
def test_scancel_mid_run_hands_the_job_back_and_another_worker_resumes_it(slurm, tmp_path):
    with running_service(f"sqlite:///{tmp_path / 'svc.db'}", tmp_path / "art") as (url, _):
        # longer than the worker's grace (half the signal lead) after the first checkpoint
        [run_id] = submit(url, {**LONG_SPEC, "training": {**LONG_SPEC["training"], "iterations": 6000}})
        first = launch(slurm, url, tmp_path, "--threads", "1", "--time", "10", "--signal-lead", "10", "--name", "first")
        logs = lambda: worker_logs(tmp_path) + slurm.log()  # noqa: E731
        # a checkpoint stored and a heartbeat's progress seen (the two travel apart: progress rides
        # the heartbeats, every few seconds, so a checkpoint alone can come before any progress)
        wait_for(lambda: "checkpoint.pt" in artifacts(url, run_id) and (get_run(url, run_id)["progress"] or 0) > 0,
                 240, "a first checkpoint and progress", logs)
        slurm.run("scancel", first)
        wait_for(lambda: ended(slurm, first), 60, "the cancelled worker to stop", logs)
        run = get_run(url, run_id)
        assert run["state"] == "queued" and run["progress"] > 0, run  # handed back at once, not left to its lease
        assert "checkpointed and handed back" in worker_logs(tmp_path)
        second = launch(slurm, url, tmp_path, "--threads", "1", "--time", "10", "--name", "second")
        run = wait_for(lambda: (r := get_run(url, run_id))["state"] in ("succeeded", "failed") and r, 300,
                       "the resumed run", logs)
        assert run["state"] == "succeeded", run
        finisher = (tmp_path / "logs" / f"second-{second}_0.log").read_text()
        assert f"run {run_id}, recoverable" in finisher and "finished: succeeded" in finisher, finisher
        doc = httpx.get(f"{url}/api/v1/runs/{run_id}/artifacts/result.json", headers=SUBMIT, timeout=30).json()
        assert doc["environment"].get("resumed_from_checkpoint"), doc["environment"]  # not started over
        history_is_intact(url, run_id, 6000, 50)
        slurm.run("scancel", second)
        wait_for(lambda: ended(slurm, second), 60, "the second worker to stop", logs)


@pytest.mark.slow
def test_the_time_limit_is_a_clean_hand_back_not_a_failure(slurm, tmp_path):
    # a run far longer than the two-minute limit. Slurm checks limits about every 30 s, so
    # the signal comes 50 to 80 s before the limit: after the worker has started and claimed
    # (its log says so, in order); it checkpoints, hands back and exits 0 before the limit
    spec = {**LONG_SPEC, "name": "endless", "training": {**LONG_SPEC["training"], "iterations": 1_000_000}}
    with running_service(f"sqlite:///{tmp_path / 'svc.db'}", tmp_path / "art") as (url, _):
        [run_id] = submit(url, spec)
        job_id = launch(slurm, url, tmp_path, "--threads", "1", "--time", "2", "--signal-lead", "50")
        logs = lambda: worker_logs(tmp_path) + slurm.log()  # noqa: E731
        tasks = wait_for(lambda: ended(slurm, job_id), 240, "the time limit", logs)
        assert tasks == {f"{job_id}_0": "COMPLETED"}, (tasks, logs())  # not TIMEOUT, not FAILED
        run = get_run(url, run_id)
        assert run["state"] == "queued" and run["error"] is None, run  # back in the queue, nothing failed
        text = (tmp_path / "logs" / f"beacon-worker-{job_id}_0.log").read_text()
        steps = [f"job {run_id} claimed", "signal 15: draining", f"job {run_id}: checkpointed and handed back"]
        assert all(step in text for step in steps), text
        assert [text.index(step) for step in steps] == sorted(text.index(step) for step in steps), text
