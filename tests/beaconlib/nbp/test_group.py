"""Grouped training: each member's numbers are those of the same spec trained alone.

The comparisons are exact on one thread (the builds CI uses give bit-identical results:
the batched matmul and the side-by-side batch norm run the single run's kernels); threads
are pinned because a GEMM split across a varying number of threads may round differently."""

from __future__ import annotations

import pytest
import torch

from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.experiments import run_experiment, run_group
from beaconlib.grouping import Member, group_key
from beaconlib.nbp.group import GroupTrainer
from beaconlib.nbp.run import build_trainer
from beaconlib.specs import parse_spec
from tests.beaconlib.conftest import small_plan
from tests.grouping import exact, require_exact_batching

TRAINING = {"iterations": 80, "log_every": 10, "checkpoint_every": 40, "snapshot_every": 20}


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def plan():
    return small_plan()


def spec(seed=0, placement=None, training=None, **extra):
    return parse_spec({"preset": "smoke", "seed": seed, "placement": placement or {"kind": "learned"},
                       "training": {**TRAINING, **(training or {})}, **extra})


def same_numbers(alone: dict, grouped: dict) -> None:
    for part in ("metrics", "placement", "error_map", "history"):
        assert grouped[part] == alone[part], part
    assert grouped["environment"]["group_size"] >= 1 and "group_size" not in alone["environment"]


@pytest.mark.parametrize("members", [
    pytest.param([spec(0), spec(1, training={"lr": 0.02}), spec(2, placement={"kind": "learned",
                  "regularizer": {"lambda0": 0.05}})], id="learned: seeds, learning rates, regulariser"),
    pytest.param([spec(0, placement={"kind": "fixed", "layout": "grid", "count": 9}),
                  spec(3, placement={"kind": "fixed", "layout": "grid", "count": 16}, training={"momentum": 0.8})],
                 id="fixed: different layouts and momenta"),
    pytest.param([spec(0, inference={"layers": "reference"}), spec(1, inference={"layers": "reference"})],
                 id="reference layers (shift after BN)"),
])
@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_each_member_gets_the_numbers_of_its_run_alone(plan, members):
    alone = [run_experiment(s, plan=plan) for s in members]
    grouped = run_group(members, plan=plan)
    for a, g in zip(alone, grouped, strict=True):
        same_numbers(a, g)
    require_exact_batching()  # the numbers above hold either way; that they came from one batch needs it
    assert [g["environment"]["group_size"] for g in grouped] == [len(members)] * len(members)


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_a_member_that_stops_leaves_and_the_others_go_on(plan):
    members = [spec(0), spec(1), spec(2)]

    def stop_at(at):
        return lambda kind, iteration, payload: kind == "metrics" and iteration >= at

    outcomes = run_group([Member(s, callback=c) for s, c in zip(members, [None, stop_at(30), None], strict=True)],
                         plan=plan)
    stopped = outcomes[1]
    assert isinstance(stopped, Cancelled) and stopped.state["iteration"] == 30
    for i in (0, 2):
        same_numbers(run_experiment(members[i], plan=plan), outcomes[i])
    # the stopped member's state is the one its run alone has there: resumed, it ends as the run alone
    resumed = run_experiment(members[1], plan=plan, resume=stopped.state)
    for part in ("metrics", "placement", "history"):
        assert resumed[part] == run_experiment(members[1], plan=plan)[part]


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_checkpoints_hold_only_their_own_member(plan):
    require_exact_batching()
    states = {}

    def keep(i):
        def callback(kind, iteration, payload):
            if kind == "checkpoint":
                states[i] = payload
        return callback

    trainers = [build_trainer(spec(s), plan, torch.device("cpu")) for s in (0, 1, 2)]
    GroupTrainer(trainers).run([keep(0), keep(1), keep(2)])
    for i in range(len(trainers)):
        for name, tensor in {**states[i]["localizer"], **{
                f"m{k}": v["momentum_buffer"] for k, v in states[i]["optimizer"]["state"].items()}}.items():
            assert tensor.untyped_storage().nbytes() == tensor.numel() * tensor.element_size(), name
    assert not torch.equal(states[0]["localizer"]["head.weight"], states[1]["localizer"]["head.weight"])


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_members_resumed_together_match_their_runs_alone(plan):
    members = [spec(0), spec(1)]
    halfway = run_group([Member(s, callback=lambda kind, it, payload: kind == "metrics" and it >= 40)
                         for s in members], plan=plan)
    finished = run_group([Member(s, resume=h.state) for s, h in zip(members, halfway, strict=True)], plan=plan)
    for s, g in zip(members, finished, strict=True):
        alone = run_experiment(s, plan=plan)
        for part in ("metrics", "placement", "history"):
            assert g[part] == alone[part]


def test_incompatible_members_are_refused(plan):
    wide = build_trainer(spec(0, inference={"width": 128}), plan, torch.device("cpu"))
    narrow = build_trainer(spec(1), plan, torch.device("cpu"))
    with pytest.raises(ValueError, match="architecture"):
        GroupTrainer([wide, narrow])
    ahead = build_trainer(spec(1), plan, torch.device("cpu"))
    ahead.step()
    with pytest.raises(ValueError, match="same iteration"):
        GroupTrainer([narrow, ahead])
    with pytest.raises(ValueError, match="group key"):
        run_group([spec(0), spec(1, training={"iterations": 90})], plan=plan)
    with pytest.raises(ValueError, match="group key"):
        run_group(
            [spec(0, placement={"kind": "fixed", "layout": "grid", "count": 9}, inference={"kind": "knn"})], plan=plan
        )


def test_group_key_is_shared_by_exactly_what_can_train_together():
    base = group_key(spec(0))
    assert base is not None and len(base) == 32
    assert group_key(spec(5, training={"lr": 0.5, "momentum": 0.5}, placement={
        "kind": "learned", "regularizer": {"lambda0": 0.3}})) == base
    for other in (spec(0, training={"iterations": 81}), spec(0, training={"batch_size": 64}),
                  spec(0, inference={"width": 128}), spec(0, channels=4), spec(0, map="map2"),
                  spec(0, placement={"kind": "fixed", "layout": "grid", "count": 9})):
        assert group_key(other) not in (None, base)
    assert (
        group_key(spec(0, placement={"kind": "fixed", "layout": "grid", "count": 9}, inference={"kind": "knn"})) is None
    )


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_shapes_the_batch_cannot_reproduce_train_alone(plan):
    # one input channel: the batched matmul takes another path than the single one
    members = [spec(0, channels=1), spec(1, channels=1)]
    grouped = run_group(members, plan=plan)
    for s, g in zip(members, grouped, strict=True):
        alone = run_experiment(s, plan=plan)
        assert g["metrics"] == alone["metrics"] and g["history"] == alone["history"]
        assert g["environment"]["group_size"] == 1  # trained alone, one after the other


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_one_members_failure_is_its_own(plan):
    members = [spec(0), spec(1, placement={"kind": "learned", "regularizer": {"lambda0": 1000.0}}), spec(2)]

    def broken(kind, iteration, payload):
        if iteration >= 30:
            raise OSError("disk full")

    left = []
    outcomes = run_group([*members, Member(spec(3), callback=broken)], plan=plan,
                         on_leave=lambda i, outcome: left.append((i, type(outcome).__name__)))
    assert isinstance(outcomes[1], BeaconLabError) and "kept no beacon" in str(outcomes[1])
    assert isinstance(outcomes[3], OSError)
    # on_leave reports a member leaving a batch; where the CPU's batching is not exact the
    # members train alone one after the other and none leaves a batch
    assert left == ([(3, "OSError")] if exact() else [])
    for i in (0, 2):
        same_numbers(run_experiment(members[i], plan=plan), outcomes[i])


def test_a_member_that_leaves_owns_its_tensors(plan):
    require_exact_batching()
    trainers = [build_trainer(spec(s), plan, torch.device("cpu")) for s in (0, 1, 2)]
    stop = lambda kind, iteration, payload: kind == "metrics" and iteration >= 20  # noqa: E731
    GroupTrainer(trainers).run([stop, None, None])
    for p in trainers[0].localizer.parameters():
        assert p.untyped_storage().nbytes() == p.numel() * p.element_size()
    for b in trainers[0].localizer.buffers():
        assert b.untyped_storage().nbytes() == b.numel() * b.element_size()


def test_compiled_specs_do_not_group():
    assert group_key(spec(0, training={"compile": True})) is None
    assert group_key(parse_spec({"preset": "quick"})) is None  # the quick preset compiles
    assert group_key(parse_spec({"preset": "quick", "training": {"compile": False}})) is not None
