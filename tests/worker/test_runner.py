"""Checkpoints load weights-only: resumes stay exact, and a crafted file runs nothing."""

from __future__ import annotations

import hashlib
import json
import pickle

import numpy as np
import pytest
import torch

from beaconlib import BeaconLabError, Cancelled, JobState, Outcome
from beaconlib.nbp.run import build_trainer
from beaconlib.sim.maps import from_dict, load_map
from beaconlib.specs import parse_spec
from tests.worker.helpers import Exploit, run_cli
from worker.runner import (
    CheckpointError,
    Ended,
    RunHooks,
    load_checkpoint,
    run_alone,
    run_spec,
    save_checkpoint,
)

TINY = {"preset": "smoke", "training": {"iterations": 120, "log_every": 10, "checkpoint_every": 60}}


def test_the_exploit_is_live(tmp_path):
    # the control: unpickled the unsafe way, the payload does run
    marker = tmp_path / "control"
    pickle.loads(pickle.dumps(Exploit(marker)))
    assert marker.exists()


@pytest.mark.parametrize("writer", ["pickle", "torch.save", "inside a checkpoint"])
def test_a_malicious_pickle_is_refused_and_never_runs(tmp_path, writer):
    marker = tmp_path / "pwned"
    path = tmp_path / "checkpoint.pt"
    if writer == "pickle":
        path.write_bytes(pickle.dumps(Exploit(marker)))
    elif writer == "torch.save":
        torch.save(Exploit(marker), path)
    else:  # a well-formed checkpoint with the payload tucked into its state
        torch.save({"format": 1, "trainer": {"iteration": 3, "history": Exploit(marker)}, "snapshots": []}, path)
    with pytest.raises(CheckpointError, match="refused: not a weights-only checkpoint") as info:
        load_checkpoint(path)
    assert "\n" not in str(info.value)
    assert not marker.exists()


def test_a_checksum_mismatch_is_refused_before_loading(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", {"iteration": 1, "x": torch.ones(3)}, [])
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert load_checkpoint(path, sha256=digest)["trainer"]["iteration"] == 1
    with pytest.raises(CheckpointError, match="does not match"):
        load_checkpoint(path, sha256="0" * 64)


@pytest.mark.parametrize("content", [b"", b"not a checkpoint at all", None])
def test_garbage_and_foreign_files_are_refused(tmp_path, content):
    path = tmp_path / "checkpoint.pt"
    if content is None:
        torch.save({"weights": torch.zeros(2)}, path)  # weights-only, but no trainer state
    else:
        path.write_bytes(content)
    with pytest.raises(CheckpointError, match="refused"):
        load_checkpoint(path)


def test_numpy_values_survive_the_weights_only_format(tmp_path):
    state = {"iteration": np.int64(5), "table": np.arange(6.0).reshape(2, 3), "pair": (np.float32(0.5), "a"),
             "gen": torch.Generator().manual_seed(1).get_state()}
    path = save_checkpoint(tmp_path / "c.pt", state, [(50, {"channels": 2, "beacons": []})])
    torch.load(path, weights_only=True)  # the file itself needs nothing else
    back = load_checkpoint(path)
    assert back["trainer"]["iteration"] == 5 and isinstance(back["trainer"]["iteration"], int)
    np.testing.assert_array_equal(back["trainer"]["table"], state["table"])
    assert back["trainer"]["pair"] == (0.5, "a") and torch.equal(back["trainer"]["gen"], state["gen"])
    assert back["snapshots"] == [(50, {"channels": 2, "beacons": []})]


def test_unsupported_state_fails_at_save_not_at_load(tmp_path):
    with pytest.raises(TypeError, match="trainer.extra"):
        save_checkpoint(tmp_path / "c.pt", {"extra": object()}, [])


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
@pytest.mark.parametrize("placement", [{"kind": "learned"}, {"kind": "fixed", "layout": "grid", "count": 12}])
def test_resume_through_a_checkpoint_file_is_exact(tmp_path, placement):
    spec = parse_spec({**TINY, "placement": placement})
    plan = load_map(spec.map)
    full = build_trainer(spec, plan, torch.device("cpu"))
    full.run()
    saved = {}

    def stop_at_checkpoint(kind, it, payload):
        if kind == "checkpoint":
            saved["path"] = save_checkpoint(tmp_path / "checkpoint.pt", payload, [(it, {"channels": 1, "beacons": []})])
            return True

    first = build_trainer(spec, plan, torch.device("cpu"))
    assert first.run(stop_at_checkpoint) is False
    torch.load(saved["path"], weights_only=True)
    loaded = load_checkpoint(saved["path"])
    resumed = build_trainer(spec, plan, torch.device("cpu"))
    resumed.load_state_dict(loaded["trainer"])
    assert resumed.iteration == 60 and loaded["snapshots"] == [(60, {"channels": 1, "beacons": []})]
    resumed.run()
    for a, b in zip(full.localizer.state_dict().values(), resumed.localizer.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    if full.layer is not None:
        assert torch.equal(full.layer.logits, resumed.layer.logits)
    assert full.history == resumed.history


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_resume_from_checkpoint_matches_uninterrupted(tmp_path):
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"preset": "smoke", "training": {"iterations": 120, "checkpoint_every": 60}}))
    # one thread each: no kernel's summation order can then follow the thread scheduling (with
    # two, the resumed history differed from iteration 61 in 2 of 4 full-suite runs on a busy
    # machine, never when run alone; the cause is not found)
    full = run_cli("run", str(spec), "--out", str(tmp_path / "full"), "-q", "--threads", "1")
    assert full.returncode == 0, full.stderr
    # the run left its last checkpoint (iteration 60); resuming from it reproduces the result
    resumed = run_cli("run", str(spec), "--out", str(tmp_path / "resumed"), "-q", "--threads", "1",
                      "--resume", str(tmp_path / "full" / "checkpoint.pt"))
    assert resumed.returncode == 0, resumed.stderr
    a = json.loads((tmp_path / "full" / "result.json").read_text())
    b = json.loads((tmp_path / "resumed" / "result.json").read_text())
    # Bit-exact across two processes: each fixes its thread count and turns OpenMP/MKL dynamic
    # threading off before torch loads, so every kernel sums in the same order (20 of 20 pairs
    # identical while two busy processes kept both cores loaded; with dynamic threading a BLAS
    # kernel once differed in its last bit, and 60 SGD steps grew that to ~0.5 %)
    assert a["environment"]["threads"] == b["environment"]["threads"] == 1
    assert a["history"] == b["history"]
    assert a["metrics"] == b["metrics"]
    assert a["placement"] == b["placement"]


# -- a run's end as one value (runner.Ended) ------------------------------------------------------
# a small open plan: the ends are the point, not map 1's geometry
PLAN = from_dict({"name": "open", "width": 1.0, "height": 1.0, "walls": [[0.5, 0.0, 0.5, 0.4]],
                  "sites": {"nx": 6, "ny": 6}})

@pytest.mark.slow  # writes the run's recording: over 1.5 s alone (docs/testing.md)
def test_a_finished_run_ends_with_its_files(tmp_path):
    ended = run_alone(parse_spec({**TINY, "training": {**TINY["training"], "iterations": 20}}), tmp_path, plan=PLAN)
    assert ended.outcome is Outcome.FINISHED and ended.error is None and not ended.retryable
    assert ended.finished.result_path.is_file() and ended.finished.result["metrics"]["rmse"] > 0


def test_a_stopped_run_ends_with_the_checkpoint_it_wrote(tmp_path):
    calls = []

    def stop_after_a_few():
        calls.append(1)
        return len(calls) > 3

    ended = run_alone(parse_spec(TINY), tmp_path, plan=PLAN, hooks=RunHooks(should_stop=stop_after_a_few))
    assert ended.outcome is Outcome.STOPPED and isinstance(ended.error, Cancelled) and ended.finished is None
    assert ended.checkpoint == tmp_path / "checkpoint.pt" and load_checkpoint(ended.checkpoint)["trainer"]
    assert ended.outcome.state(cancel_requested=True) is JobState.CANCELLED
    assert ended.outcome.state() is JobState.QUEUED  # a drain: back to the queue, to resume
    with pytest.raises(Cancelled):  # run_spec raises the same stop
        run_spec(parse_spec(TINY), tmp_path / "again", plan=PLAN, hooks=RunHooks(should_stop=lambda: True))


def test_a_failure_says_whether_another_attempt_may_do_better(tmp_path):
    spec_error = run_alone(parse_spec({**TINY, "placement": {"kind": "fixed", "layout": "nbp:nosuch"}}), tmp_path,
                           plan=PLAN)
    assert spec_error.outcome is Outcome.FAILED and isinstance(spec_error.error, BeaconLabError)
    assert not spec_error.retryable  # the spec's own: it would fail the same way again

    def flaky():
        raise OSError("disk full")

    transient = run_alone(parse_spec(TINY), tmp_path / "b", plan=PLAN, hooks=RunHooks(should_stop=flaky))
    assert transient.outcome is Outcome.FAILED and isinstance(transient.error, OSError) and transient.retryable
    assert transient.outcome.state() is JobState.FAILED


def test_an_exception_to_propagate_is_not_absorbed(tmp_path):
    class Refused(Exception):
        pass

    def refuse():
        raise Refused

    with pytest.raises(Refused):
        run_alone(parse_spec(TINY), tmp_path, plan=PLAN, propagate=(Refused,), hooks=RunHooks(should_stop=refuse))


def test_a_groups_raw_ends_are_sorted_in_one_place():
    assert Ended.of({"metrics": {}}).outcome is Outcome.FINISHED
    assert Ended.of(False).outcome is Outcome.STOPPED
    stop = Cancelled()
    assert Ended.of(stop).outcome is Outcome.STOPPED and Ended.of(stop).error is stop
    boom = RuntimeError("boom")
    assert Ended.of(boom).outcome is Outcome.FAILED and Ended.of(boom).retryable
