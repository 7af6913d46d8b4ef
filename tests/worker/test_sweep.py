"""Local sweeps: points expanded and validated one line each, grouped where they can train as
one model, each point's numbers those of its run alone."""

from __future__ import annotations

import json

import pytest
import torch

from beaconlib import BeaconLabError, Outcome, parse_spec, run_experiment
from tests.grouping import require_exact_batching
from tests.worker.helpers import run_cli
from worker.specfile import SpecFileError
from worker.sweep import run_sweep, sweep_specs

FIXED = {"preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 9},
         "training": {"iterations": 60, "log_every": 10}}


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_points_are_validated_with_their_path():
    with pytest.raises(SpecFileError, match=r"s\.json: sweep\.training\.: must be a dotted spec path"):
        sweep_specs(FIXED, {"training.": [1]}, "s.json")
    with pytest.raises(SpecFileError, match=r"s\.json: sweep point channels=0: channels"):
        sweep_specs(FIXED, {"channels": [4, 0]}, "s.json")
    with pytest.raises(SpecFileError, match="non-empty list"):
        sweep_specs(FIXED, {"seed": []}, "s.json")
    points = sweep_specs(FIXED, {"seed": [0, 1], "training.lr": [0.01, 0.02]}, "s.json")
    assert [p for p, _ in points] == [{"seed": s, "training.lr": lr} for s in (0, 1) for lr in (0.01, 0.02)]


def test_a_sweep_runs_grouped_with_each_point_as_alone(tmp_path, one_thread):
    require_exact_batching()
    points = sweep_specs(FIXED, {"seed": [0, 1, 2], "training.iterations": [60, 70]}, "s.json")
    specs = [s for _, s in points]
    outcomes = run_sweep(specs, tmp_path, group=2)
    sizes = [o.finished.result["environment"].get("group_size") for o in outcomes]
    # six points, two iteration counts: the three of each count in a group of two and one alone
    assert sorted(sizes, key=str) == sorted([2, 2, 2, 2, None, None], key=str)
    for spec, outcome in zip(specs, outcomes, strict=True):
        alone = run_experiment(spec)
        result = outcome.finished.result
        assert result["metrics"] == alone["metrics"] and result["history"] == alone["history"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"point-{i:03d}" for i in range(6)]


@pytest.mark.slow  # a real process
def test_the_cli_runs_a_sweep_section_in_groups(tmp_path):
    require_exact_batching()
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({**FIXED, "sweep": {"seed": [0, 1]}}))
    res = run_cli("run", str(spec), "--out", str(tmp_path / "out"), "--group", "2", "--threads", "1", "--quiet")
    assert res.returncode == 0, res.stderr
    docs = [json.loads((tmp_path / "out" / f"point-{i:03d}" / "result.json").read_text()) for i in (0, 1)]
    assert [d["environment"]["group_size"] for d in docs] == [2, 2]
    assert [parse_spec(d["spec"]).seed for d in docs] == [0, 1]
    bad = run_cli("run", str(spec), "--sweep", "channels=0", "--quiet")
    assert bad.returncode != 0 and "sweep point" in bad.stderr and "channels" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow  # a real process
@pytest.mark.parametrize("section", [["seed"], "seed=0,1", []])
def test_a_sweep_section_that_is_not_a_mapping_is_one_line(tmp_path, section):
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({**FIXED, "sweep": section}))
    res = run_cli("run", str(spec), "--out", str(tmp_path / "out"), "--quiet")
    assert res.returncode == 2 and res.stderr.strip().endswith("sweep: must map dotted spec paths to lists of values")
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("group", [1, 2])
def test_a_failed_point_is_its_own_and_the_others_results_are_kept(tmp_path, one_thread, group):
    """A point whose layout does not exist fails when it builds (it validates): it is its
    exception in its place, and the other point's result is the one it gets alone."""
    points = sweep_specs(FIXED, {"placement.layout": ["grid", "nbp:nosuch"]}, "s.json")
    outcomes = run_sweep([s for _, s in points], tmp_path, group=group)
    assert outcomes[0].finished.result["metrics"] == run_experiment(points[0][1])["metrics"]
    assert outcomes[1].outcome is Outcome.FAILED and outcomes[1].finished is None
    assert isinstance(outcomes[1].error, BeaconLabError) and "nosuch" in str(outcomes[1].error)
    assert not outcomes[1].retryable  # the spec's own error: another attempt would fail the same way


@pytest.mark.slow  # a real process
def test_the_cli_prints_one_line_per_failed_point_and_the_others_table(tmp_path):
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({**FIXED, "sweep": {"placement.layout": ["nbp:nosuch", "grid", "nbp:other"]}}))
    res = run_cli("run", str(spec), "--out", str(tmp_path / "out"), "--threads", "1")
    assert res.returncode == 1, res.stderr
    failed = [line for line in res.stderr.splitlines() if line.startswith("failed:")]
    assert len(failed) == 2 and "point-000" in failed[0] and "point-002" in failed[1]
    assert all("unknown NBP layout" in line for line in failed)
    assert "point-001" in res.stdout and "rmse" in res.stdout and "Traceback" not in res.stderr
    assert (tmp_path / "out" / "point-001" / "result.json").is_file()
