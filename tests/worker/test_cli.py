from __future__ import annotations

import json

import pytest
import torch

from beaconlib import ResultDocument
from tests.worker.helpers import Exploit, run_cli


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_local_run_writes_result_and_prints_table(learned_run):
    out, res = learned_run
    doc = json.loads((out / "result.json").read_text())
    ResultDocument.model_validate(doc)
    assert doc["kind"] == "localization" and doc["spec"]["name"] == "smoke-learned"
    assert set(doc["environment"]) == {"versions", "device", "seed", "threads", "omp_dynamic", "mkl_dynamic",
                                        "omp_wait_policy"}
    assert doc["environment"]["threads"] == 1  # BEACON_THREADS (tests/conftest.py; the default: test_threads)
    assert doc["environment"]["omp_dynamic"] == doc["environment"]["mkl_dynamic"] == "FALSE"
    assert len(doc["history"]["iteration"]) == 20 and "rmse" in res.stdout
    assert "recording.rrd" in res.stdout


@pytest.mark.slow  # starts a process (docs/testing.md)
@pytest.mark.parametrize("content,needle", [
    ('{"preset": "smoke", "channels": 0}', "channels:"),
    ('{"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon77"}}', "placement.layout"),
    ("{broken", "not valid JSON"),
])
def test_cli_errors_are_messages_not_tracebacks(tmp_path, content, needle):
    spec = tmp_path / "spec.json"
    spec.write_text(content)
    res = run_cli("run", str(spec), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_resume_from_a_malicious_checkpoint_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "checkpoint.pt"
    torch.save(Exploit(marker), evil)
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"preset": "smoke", "training": {"iterations": 20}}))
    res = run_cli("run", str(spec), "--out", str(tmp_path / "o"), "-q", "--resume", str(evil))
    assert res.returncode == 2 and "not a weights-only checkpoint" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and not marker.exists()
