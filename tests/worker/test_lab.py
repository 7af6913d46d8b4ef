"""A newcomer's first hour, as the README's quick start types it: ``beacon-lab up``, the first
submit that waits, ``show``, the run's error map, ``beacon-lab down``; real
processes, and no option the README does not show."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from tests.service.helpers import running_service
from worker.local import LocalService

pytestmark = pytest.mark.slow  # real processes end to end
ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def command(name: str, *args: str, home: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("BEACON_API", "BEACON_TOKEN")}
    return subprocess.run([str(BIN / name), *args], cwd=ROOT, env={**env, "BEACON_HOME": str(home)},
                          capture_output=True, text=True, timeout=timeout)


def test_up_submit_wait_error_map_down(tmp_path):
    home = tmp_path / "home"
    up = command("beacon-lab", "up", "--port", "0", home=home)
    assert up.returncode == 0, up.stderr
    try:
        record = LocalService.read(home)
        assert record is not None and record.api in up.stdout and len(record.alive()) == 2
        assert f"{record.api}/ui " in up.stdout  # the pages' address
        assert stat.S_IMODE((home / "token").stat().st_mode) == 0o600
        assert stat.S_IMODE(home.stat().st_mode) == 0o700  # the database and logs too
        # the README's first submit: a run worth reading (far from chance), in about half a minute
        submitted = command("beacon-worker", "submit", "examples/first_map1.json", "--wait", home=home)
        assert submitted.returncode == 0, submitted.stdout + submitted.stderr
        assert "succeeded" in submitted.stdout
        assert "experiment 1: " in submitted.stderr  # plain progress lines: stderr is no terminal here
        shown = command("beacon-worker", "show", "1", home=home)
        assert shown.returncode == 0 and "of chance" in shown.stdout and "near chance" not in shown.stdout
        assert "install-sheet" in shown.stdout
        listed = command("beacon-worker", "runs", "list", home=home)
        assert listed.returncode == 0 and "optimized" in listed.stdout
        picture = tmp_path / "map.png"
        fetched = command("beacon-worker", "runs", "error-map", "1", "-o", str(picture), home=home)
        assert fetched.returncode == 0, fetched.stderr
        assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        nowhere = command("beacon-worker", "runs", "error-map", "1", "-o", str(tmp_path / "no" / "map.png"), home=home)
        assert nowhere.returncode == 2 and "cannot be written" in nowhere.stderr and "Traceback" not in nowhere.stderr
        worker_log = (home / "worker-1.log").read_text()
        assert "job 1 claimed" in worker_log and "job 1 finished: succeeded" in worker_log
    finally:
        down = command("beacon-lab", "down", home=home)
    assert down.returncode == 0, down.stderr
    assert not record.alive() and not (home / "local.json").exists() and not (home / "token").exists()
    assert command("beacon-lab", "status", home=home).returncode == 1


def test_a_second_up_is_refused_while_one_runs(tmp_path):
    home = tmp_path / "home"
    assert command("beacon-lab", "up", "--port", "0", "--workers", "0", home=home).returncode == 0
    try:
        again = command("beacon-lab", "up", "--port", "0", home=home)
        assert again.returncode == 1 and "already running" in again.stderr
    finally:
        assert command("beacon-lab", "down", home=home).returncode == 0


def test_token_problems_are_told_apart_with_the_services_reason(tmp_path):
    home = tmp_path / "nobody"  # no local service, so no token to fall back on
    with running_service(f"sqlite:///{tmp_path / 'db.sqlite'}", tmp_path / "art") as (url, _proc):
        missing = command("beacon-worker", "maps", "list", "--api", url, home=home)
        wrong = command("beacon-worker", "maps", "list", "--api", url, "--token", "not-a-token", home=home)
        scope = command("beacon-worker", "maps", "list", "--api", url, "--token", "wrk-token", home=home)
    assert (missing.returncode, wrong.returncode, scope.returncode) == (3, 3, 3)
    assert "no token given" in missing.stderr
    assert "refused the token: invalid token" in wrong.stderr
    assert "token lacks the 'read' scope" in scope.stderr
    for res in (missing, wrong, scope):
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr  # one line, never wrapped


def test_a_service_that_refuses_connections_is_reported_at_once_with_beacon_lab_up(tmp_path):
    res = command("beacon-worker", "submit", "examples/learned_map1.json", "--api", "http://127.0.0.1:9",
                  "--token", "t", "--retry-seconds", "3", home=tmp_path)
    [line] = res.stderr.strip().splitlines()
    assert res.returncode == 1 and line.startswith("error: no Beacon Lab service answers at http://127.0.0.1:9")
    assert "beacon-lab up" in line and "Traceback" not in res.stderr


def test_a_stale_record_never_signals_a_process_that_is_not_ours(tmp_path):
    """After a reboot the ids in local.json may belong to anything: down must leave them be."""
    home = tmp_path / "home"
    home.mkdir()
    stranger = subprocess.Popen(["sleep", "60"])
    try:
        LocalService(api="http://127.0.0.1:9", service_pid=stranger.pid, worker_pids=[stranger.pid],
                     started=0.0).write(home)
        assert command("beacon-lab", "down", "--timeout", "1", home=home).returncode == 0
        assert stranger.poll() is None  # still running
        assert LocalService.read(home) is None
    finally:
        stranger.kill()
        stranger.wait()
