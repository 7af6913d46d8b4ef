"""The service starts without the heavy libraries: torch, rerun-sdk, ezdxf and scikit-learn
load only with the request that needs them (a DXF upload, an experiment recording), not with
every service process a deployment, a test or a benchmark starts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a real process: its own sys.modules
ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "rerun", "ezdxf", "sklearn")
PROBE = """
import json, sys
from service.app import create_app
from service.settings import Settings
create_app(Settings(database_url="sqlite:///{db}", artifact_dir={art!r}, tokens={{}}))
print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)))
"""


def test_a_service_starts_without_torch_rerun_ezdxf_or_scikit_learn(tmp_path):
    probe = PROBE.format(db=tmp_path / "svc.db", art=str(tmp_path / "art"), heavy=HEAVY)
    res = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.strip().splitlines()[-1]) == []
