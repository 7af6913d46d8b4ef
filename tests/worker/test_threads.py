from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.worker.helpers import run_cli
from worker.threads import available_cpus


@pytest.mark.slow  # starts a process (docs/testing.md)
@pytest.mark.parametrize("how", ["option", "environment", "default"])
def test_run_fixes_its_thread_count_and_records_it(tmp_path, how):
    spec = tmp_path / "sel.json"
    spec.write_text(json.dumps({"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}}))
    args = ["run", str(spec), "--out", str(tmp_path / "sel"), "-q"]
    env = dict(os.environ, OMP_DYNAMIC="TRUE", MKL_DYNAMIC="TRUE")  # overridden, not inherited
    env.pop("BEACON_THREADS", None)  # tests/conftest.py sets it for every other child
    if how == "option":
        args += ["--threads", "1"]
    elif how == "environment":
        env["BEACON_THREADS"] = "1"
    res = run_cli(*args, env=env)
    assert res.returncode == 0, res.stderr
    environment = json.loads((tmp_path / "sel" / "result.json").read_text())["environment"]
    # the default: every CPU the process may run on
    assert environment["threads"] == (available_cpus() if how == "default" else 1)
    assert environment["omp_dynamic"] == environment["mkl_dynamic"] == "FALSE"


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
