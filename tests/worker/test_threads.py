from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.worker.helpers import run_cli
from worker.threads import available_cpus

CALLER = ("BEACON_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OMP_WAIT_POLICY")


@pytest.mark.slow  # starts a process (docs/testing.md)
@pytest.mark.parametrize("how,told,expected", [
    ("option", {"OMP_NUM_THREADS": "2"}, 1),  # --threads wins over everything
    ("environment", {"OMP_NUM_THREADS": "2"}, 1),  # BEACON_THREADS wins over the caller's OpenMP count
    ("omp", {"OMP_NUM_THREADS": "1"}, 1),  # the caller's OMP_NUM_THREADS reaches torch's pool
    ("omp-list", {"OMP_NUM_THREADS": "1,1"}, 1),  # OpenMP's nested form: its first level
    ("mkl", {"MKL_NUM_THREADS": "1"}, 1),
    ("invalid", {"OMP_NUM_THREADS": "lots"}, None),  # ignored, as OpenMP would: the default
    ("default", {}, None),  # nobody said: every CPU the process may run on
])
def test_run_fixes_its_thread_count_and_records_it(tmp_path, how, told, expected):
    spec = tmp_path / "sel.json"
    spec.write_text(json.dumps({"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}}))
    args = ["run", str(spec), "--out", str(tmp_path / "sel"), "-q"]
    env = {k: v for k, v in os.environ.items() if k not in CALLER}  # the suite sets some of them
    env.update(OMP_DYNAMIC="TRUE", MKL_DYNAMIC="TRUE", **told)  # dynamic: overridden, not inherited
    if how == "option":
        args += ["--threads", "1"]
    elif how == "environment":
        env["BEACON_THREADS"] = "1"
    res = run_cli(*args, env=env)
    assert res.returncode == 0, res.stderr
    environment = json.loads((tmp_path / "sel" / "result.json").read_text())["environment"]
    assert environment["threads"] == (expected or available_cpus())
    assert environment["omp_dynamic"] == environment["mkl_dynamic"] == "FALSE"
    assert environment["omp_wait_policy"] == "PASSIVE"  # waiting threads sleep: sharing CPUs degrades gently


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_a_callers_wait_policy_is_kept(tmp_path):
    spec = tmp_path / "sel.json"
    spec.write_text(json.dumps({"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}}))
    env = dict(os.environ, OMP_WAIT_POLICY="ACTIVE")
    res = run_cli("run", str(spec), "--out", str(tmp_path / "sel"), "-q", env=env)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "sel" / "result.json").read_text())["environment"]["omp_wait_policy"] == "ACTIVE"


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_thread_environment_is_set_before_torch_loads():
    # the CLI entry module must pin OpenMP/MKL before anything imports torch: they read it once
    # (the CLI itself loads torch only inside `run` and `serve`, tests/worker/test_cli_imports.py)
    probe = """
import builtins, os, sys
seen, real = [], builtins.__import__
def spy(name, *args, **kwargs):
    if name.split(".")[0] == "torch" and "torch" not in sys.modules and not seen:
        seen.append((os.environ.get("OMP_DYNAMIC"), os.environ.get("MKL_DYNAMIC"), os.environ.get("OMP_NUM_THREADS")))
    return real(name, *args, **kwargs)
builtins.__import__ = spy
import worker.cli
import worker.runner  # what `run` loads: torch comes with it, after the CLI module pinned the pool
print(seen)
"""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_DYNAMIC", "MKL_DYNAMIC", "OMP_NUM_THREADS")}
    env["BEACON_THREADS"] = "3"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[('FALSE', 'FALSE', '3')]"


def _threads_module(monkeypatch, **env):
    for name in CALLER:
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    from worker import threads
    return threads


def test_the_count_comes_from_the_first_source_that_says(monkeypatch):
    threads = _threads_module(monkeypatch, OMP_NUM_THREADS="3", MKL_NUM_THREADS="5")
    assert threads.thread_source() == (3, "OMP_NUM_THREADS")
    monkeypatch.setenv("BEACON_THREADS", "7")
    assert threads.thread_source() == (7, "BEACON_THREADS")
    monkeypatch.setenv("BEACON_THREADS", "0")  # invalid: left for the CLI option to refuse
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert threads.thread_source() == (5, "MKL_NUM_THREADS")
    monkeypatch.delenv("MKL_NUM_THREADS")
    assert threads.thread_source() == (available_cpus(), "cpus")


def test_the_busy_note_names_the_fix_only_when_the_count_was_nobodys_choice(monkeypatch):
    threads = _threads_module(monkeypatch)
    cpus = available_cpus()
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (cpus + 0.5, 0.0, 0.0))
    note = threads.busy_note(max(2, cpus), "cpus")
    assert note is not None and "BEACON_THREADS=1" in note and f"on {cpus} CPUs" in note
    assert threads.busy_note(2, "OMP_NUM_THREADS") is None  # the caller chose
    assert threads.busy_note(1, "cpus") is None  # one thread cannot oversubscribe
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (cpus - 0.5, 0.0, 0.0))
    assert threads.busy_note(max(2, cpus), "cpus") is None  # an idle machine: nothing to say


def test_local_workers_share_the_cpus_unless_told(monkeypatch):
    from worker import local
    monkeypatch.setattr(local, "CHOSEN", (4, "cpus"))
    assert local.shared_threads(1) is None  # one worker: its own default, every CPU
    assert local.shared_threads(2) == 2 and local.shared_threads(8) == 1
    monkeypatch.setattr(local, "CHOSEN", (4, "OMP_NUM_THREADS"))
    assert local.shared_threads(2) is None  # the caller's count reaches each worker unchanged
