"""The client commands answer at once: ``--help``, ``runs list`` and ``submit`` of a bad spec
never import torch, rerun or scikit-learn (seconds to load; the times are
benchmarks/cli_latency.py's). Each command runs in a real process, which reports the modules
it had loaded as it exits."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.service.helpers import SUBMIT
from tests.worker.helpers import real_service

pytestmark = pytest.mark.slow  # a real process per command
ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "rerun", "sklearn")
PROBE = """
import atexit, sys
atexit.register(lambda: print("LOADED " + json.dumps(sorted(m for m in HEAVY if m in sys.modules)), file=sys.stderr))
import json
HEAVY = {heavy!r}
sys.argv = ["beacon-worker", *{args!r}]
from worker.cli import main
main()
"""


def loaded(*args: str, api: str, tmp_path: Path) -> tuple[subprocess.CompletedProcess, list[str]]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("BEACON_")}
    env.update(BEACON_API=api, BEACON_TOKEN=SUBMIT["Authorization"].split()[1], BEACON_HOME=str(tmp_path))
    res = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY, args=list(args))], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    line = [ln for ln in res.stderr.splitlines() if ln.startswith("LOADED ")][-1]
    return res, json.loads(line.removeprefix("LOADED "))


def test_client_commands_load_no_torch_rerun_or_scikit_learn(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"map": "map1", "training": {"iteratons": 10}}))
    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"preset": "smoke", "sweep": {"channels": [4, 0]}}))
    with real_service(tmp_path) as (api, _app):
        for args, code, needle in ((["--help"], 0, "submit"), (["runs", "list"], 0, "newest first"),
                                   (["submit", str(bad)], 2, "did you mean 'training.iterations'"),
                                   (["submit", str(sweep)], 2, "sweep point channels=0"),
                                   (["run", str(bad)], 2, "did you mean 'training.iterations'"),
                                   (["maps", "list"], 0, "map1")):
            res, heavy = loaded(*args, api=api, tmp_path=tmp_path)
            assert res.returncode == code, (args, res.stderr)
            assert needle in res.stdout + res.stderr, (args, res.stdout, res.stderr)
            assert heavy == [], (args, heavy)


def test_the_probe_sees_torch_where_a_command_loads_it(tmp_path):
    """The check can fail: ``run`` of a good spec loads torch, and the probe reports it."""
    spec = tmp_path / "ok.json"
    spec.write_text(
        json.dumps(
            {
                "preset": "smoke",
                "channels": 4,
                "placement": {"kind": "fixed", "layout": "perimeter", "count": 4},
                "inference": {"kind": "ranging"},
            }
        )
    )
    res, heavy = loaded("run", str(spec), "--out", str(tmp_path / "out"), "--quiet", api="http://127.0.0.1:9",
                        tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "torch" in heavy
