import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import rerun.chunk as rrc
import torch

from tests.worker.helpers import Exploit
from worker.results import ResultDocument
from worker.threads import available_cpus


def entity_rows(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for chunk in rrc.RrdReader(str(path)).store().stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return counts


def run_cli(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", "worker", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600, env=env)


@pytest.fixture(scope="module")
def learned_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("learned")
    spec = tmp / "spec.yaml"
    spec.write_text("name: smoke-learned\npreset: smoke\ntraining:\n  iterations: 200\n  log_every: 10\n")
    res = run_cli("run", str(spec), "--out", str(tmp / "out"))
    assert res.returncode == 0, res.stderr
    return tmp / "out", res


def test_local_run_writes_result_and_prints_table(learned_run):
    out, res = learned_run
    doc = json.loads((out / "result.json").read_text())
    ResultDocument.model_validate(doc)
    assert doc["kind"] == "localization" and doc["spec"]["name"] == "smoke-learned"
    assert set(doc["environment"]) == {"versions", "device", "seed", "threads", "omp_dynamic", "mkl_dynamic"}
    assert doc["environment"]["threads"] == available_cpus()  # the default: every CPU it may use
    assert doc["environment"]["omp_dynamic"] == doc["environment"]["mkl_dynamic"] == "FALSE"
    assert len(doc["history"]["iteration"]) == 20 and "rmse" in res.stdout
    assert "recording.rrd" in res.stdout


def test_recording_reads_back_with_entities_and_rows(learned_run):
    out, _ = learned_run
    path = out / "recording.rrd"
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(path)],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    rows = entity_rows(path)
    # 20 logged points + one static SeriesLines style row per series
    assert rows["/metrics/loss"] == 21 and rows["/metrics/beacons"] == 21 and rows["/metrics/alpha"] == 21
    assert rows["/map/walls"] == 1 and rows["/map/sites"] == 1
    assert rows["/map/beacons"] == 200 // 50  # one placement snapshot every 50 iterations
    assert "/map/error_map" in rows


def test_baseline_and_study_recordings(tmp_path):
    knn = tmp_path / "knn.json"
    knn.write_text(json.dumps({"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                               "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.04}}}))
    assert run_cli("run", str(knn), "--out", str(tmp_path / "knn"), "-q").returncode == 0
    rows = entity_rows(tmp_path / "knn" / "recording.rrd")
    assert rows["/curves/knn/validation_rmse"] == 4 + 1 and rows["/map/beacons"] == 1
    sel = tmp_path / "sel.json"
    sel.write_text(json.dumps({"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}}))
    assert run_cli("run", str(sel), "--out", str(tmp_path / "sel"), "-q").returncode == 0
    rows = entity_rows(tmp_path / "sel" / "recording.rrd")
    assert rows["/curves/local-crlb"] == 3 + 1 and rows["/curves/global-crlb"] == 3 + 1
    doc = json.loads((tmp_path / "sel" / "result.json").read_text())
    assert doc["curve"]["c"] == [3, 4, 5]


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


def test_resume_from_checkpoint_matches_uninterrupted(tmp_path):
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"preset": "smoke", "training": {"iterations": 120, "checkpoint_every": 60}}))
    full = run_cli("run", str(spec), "--out", str(tmp_path / "full"), "-q")
    assert full.returncode == 0, full.stderr
    # the run left its last checkpoint (iteration 60); resuming from it reproduces the result
    resumed = run_cli("run", str(spec), "--out", str(tmp_path / "resumed"), "-q",
                      "--resume", str(tmp_path / "full" / "checkpoint.pt"))
    assert resumed.returncode == 0, resumed.stderr
    a = json.loads((tmp_path / "full" / "result.json").read_text())
    b = json.loads((tmp_path / "resumed" / "result.json").read_text())
    # Bit-exact across two processes: each fixes its thread count and turns OpenMP/MKL dynamic
    # threading off before torch loads, so every kernel sums in the same order (20 of 20 pairs
    # identical while two busy processes kept both cores loaded; with dynamic threading a BLAS
    # kernel once differed in its last bit, and 60 SGD steps grew that to ~0.5 %)
    assert a["environment"]["threads"] == b["environment"]["threads"]
    assert a["history"] == b["history"]
    assert a["metrics"] == b["metrics"]
    assert a["placement"] == b["placement"]


@pytest.mark.parametrize("how", ["option", "environment"])
def test_run_fixes_its_thread_count_and_records_it(tmp_path, how):
    spec = tmp_path / "sel.json"
    spec.write_text(json.dumps({"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}}))
    args = ["run", str(spec), "--out", str(tmp_path / "sel"), "-q"]
    env = dict(os.environ, OMP_DYNAMIC="TRUE", MKL_DYNAMIC="TRUE")  # overridden, not inherited
    if how == "option":
        args += ["--threads", "1"]
    else:
        env["BEACON_THREADS"] = "1"
    res = run_cli(*args, env=env)
    assert res.returncode == 0, res.stderr
    environment = json.loads((tmp_path / "sel" / "result.json").read_text())["environment"]
    assert environment["threads"] == 1
    assert environment["omp_dynamic"] == environment["mkl_dynamic"] == "FALSE"


def test_thread_environment_is_set_before_torch_loads():
    # the CLI entry module must pin OpenMP/MKL before anything imports torch: they read it once
    probe = """
import builtins, os, sys
seen, real = [], builtins.__import__
def spy(name, *args, **kwargs):
    if name.split(".")[0] == "torch" and "torch" not in sys.modules and not seen:
        seen.append((os.environ.get("OMP_DYNAMIC"), os.environ.get("MKL_DYNAMIC"), os.environ.get("OMP_NUM_THREADS")))
    return real(name, *args, **kwargs)
builtins.__import__ = spy
import worker.cli
print(seen)
"""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_DYNAMIC", "MKL_DYNAMIC", "OMP_NUM_THREADS")}
    env["BEACON_THREADS"] = "3"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[('FALSE', 'FALSE', '3')]"


def test_resume_from_a_malicious_checkpoint_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "checkpoint.pt"
    torch.save(Exploit(marker), evil)
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"preset": "smoke", "training": {"iterations": 20}}))
    res = run_cli("run", str(spec), "--out", str(tmp_path / "o"), "-q", "--resume", str(evil))
    assert res.returncode == 2 and "not a weights-only checkpoint" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and not marker.exists()
