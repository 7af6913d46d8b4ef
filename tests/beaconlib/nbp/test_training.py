from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from beaconlib.errors import Cancelled
from beaconlib.experiments import run_experiment
from beaconlib.nbp.run import build_trainer
from beaconlib.nbp.training import TrainConfig, training_locations
from beaconlib.sim.geometry import count_crossings, crossing_eps
from beaconlib.sim.maps import load_map
from beaconlib.sim.propagation import continuous_phases, uniform_phases
from beaconlib.specs import parse_spec
from tests.beaconlib.conftest import small_plan

TINY = {"preset": "smoke", "training": {"iterations": 120, "log_every": 10, "checkpoint_every": 60}}


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_tiny_learned_run_lowers_the_loss():
    spec = parse_spec(TINY)
    result = run_experiment(spec, plan=small_plan())  # map1's size (1 wide), a tenth of its walls
    mse = result["history"]["mse"]
    assert np.mean(mse[-3:]) < 0.5 * np.mean(mse[:2])
    assert result["metrics"]["rmse"] < 0.35  # better than guessing the centre (about 0.35)
    assert result["metrics"]["num_beacons"] == len(result["placement"]["beacons"]) > 0
    assert len(result["error_map"]["values"]) == len(result["error_map"]["y"])


@pytest.mark.parametrize("placement, map_name", [
    ({"kind": "learned"}, None),  # the small fixture map
    pytest.param({"kind": "fixed", "layout": "nbp:beacon9"}, "map1", marks=pytest.mark.slow),  # its layout
])
def test_amplitude_table_equals_the_direct_model(placement, map_name):
    spec = parse_spec({**TINY, "placement": placement})
    plan = load_map(map_name) if map_name else small_plan()
    trainer = build_trainer(spec, plan, torch.device("cpu"))
    idx = torch.randint(len(trainer.lattice_points), (50,), generator=torch.Generator().manual_seed(3))
    direct = trainer.rf.amplitudes(plan, trainer.lattice_points[idx].double(), trainer.sites.double())
    assert trainer.lattice_amplitudes.shape == (len(trainer.lattice_points), len(trainer.sites))
    assert torch.allclose(trainer.lattice_amplitudes[idx], direct.float(), rtol=1e-4)


def test_localizer_learning_rate_follows_the_schedule():
    spec = parse_spec({**TINY, "training": {**TINY["training"], "iterations": 40, "lr_decay_start": 0.5}})
    trainer = build_trainer(spec, small_plan(), torch.device("cpu"))
    rates = []
    for _ in range(40):
        trainer.step()
        rates.append(trainer.optimizer.param_groups[0]["lr"])
    assert rates[:21] == [spec.training.lr] * 21
    assert rates[30] == pytest.approx(spec.training.lr * 0.5)
    assert all(a > b for a, b in zip(rates[20:], rates[21:], strict=False))
    assert parse_spec({"preset": "paper"}).training.lr_decay_start is None  # the paper: constant


def test_checkpoint_resume_is_exact():
    spec = parse_spec(TINY)
    plan = small_plan()
    full = build_trainer(spec, plan, torch.device("cpu"))
    full.run()
    saved = {}

    def stop_at_checkpoint(kind, it, payload):
        if kind == "checkpoint":
            saved["state"] = payload
            return True

    first = build_trainer(spec, plan, torch.device("cpu"))
    assert first.run(stop_at_checkpoint) is False
    resumed = build_trainer(spec, plan, torch.device("cpu"))
    resumed.load_state_dict(saved["state"])
    assert resumed.iteration == 60
    resumed.run()
    for a, b in zip(full.localizer.state_dict().values(), resumed.localizer.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert torch.equal(full.layer.logits, resumed.layer.logits)
    assert full.history == resumed.history


def test_cancel_raises_with_state():
    spec = parse_spec(TINY)
    with pytest.raises(Cancelled) as info:
        run_experiment(spec, plan=small_plan(), callback=lambda kind, it, p: kind == "metrics" and it >= 30)
    assert info.value.state["iteration"] == 30


@pytest.mark.slow  # nbp:beacon6 is a map1 layout
def test_fixed_placement_with_learned_localizer():
    spec = parse_spec({**TINY, "placement": {"kind": "fixed", "layout": "nbp:beacon6"}})
    result = run_experiment(spec)
    assert result["metrics"]["num_beacons"] == 40
    assert result["history"]["beacons"][-1] == 40


@pytest.mark.slow
def test_compiled_training_forward_matches_eager():
    """``training.compile`` changes how the forward runs, not what it computes: a few steps
    from the same seed end with nearly the same weights (fused kernels round differently).
    A fixed placement: Adam's first steps on near-zero logit gradients are sign-like, so a
    learned placement would amplify rounding differences into different trajectories."""
    spec = {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon9"}, "training": {"iterations": 20}}
    plan = load_map("map1")
    eager = build_trainer(parse_spec(spec), plan, torch.device("cpu"))
    compiled = build_trainer(parse_spec({**spec, "training": {"iterations": 20, "compile": True}}), plan,
                             torch.device("cpu"))
    assert compiled._train_forward is not compiled.localizer
    for _ in range(5):
        a, b = eager.step(), compiled.step()
        assert b["mse"] == pytest.approx(a["mse"], rel=1e-4)
    for x, y in zip(eager.localizer.parameters(), compiled.localizer.parameters(), strict=True):
        assert torch.allclose(x, y, atol=1e-5)
    from torch._dynamo.utils import counters

    assert counters["stats"]["unique_graphs"] >= 1  # it did compile, not fall back


def test_uniform_locations_are_a_fixed_set_with_exact_crossings():
    plan = small_plan()
    spec = parse_spec({"preset": "smoke", "training": {"locations": "uniform", "location_count": 2000,
                                                       "iterations": 5}})
    points, counts = training_locations(plan, TrainConfig.from_spec(spec), plan.sites, None, seed=3)
    again, _ = training_locations(plan, TrainConfig.from_spec(spec), plan.sites, None, seed=3)
    assert points.shape == (2000, 2) and torch.equal(points, again)  # drawn once, from the seed
    assert (points[:, 0] >= 0).all() and (points[:, 0] <= plan.width).all()
    assert (points[:, 1] >= 0).all() and (points[:, 1] <= plan.height).all()
    # off any lattice: the points are not on a 0.004 grid
    assert ((points / 0.004 - (points / 0.004).round()).abs() > 1e-3).float().mean() > 0.9
    direct = count_crossings(points.double(), plan.sites, plan.walls, crossing_eps(plan))
    assert torch.equal(counts, direct) and counts.max() > 0
    trainer = build_trainer(spec, plan, torch.device("cpu"))
    assert len(trainer.lattice_points) == 2000


def test_continuous_phases_are_not_on_the_sliced_grid():
    g = torch.Generator().manual_seed(0)
    step = 2 * math.pi / 32768
    sliced, continuous = uniform_phases((4000,), g), continuous_phases((4000,), g)
    assert torch.allclose(sliced / step, (sliced / step).round(), atol=1e-3)
    assert ((continuous / step - (continuous / step).round()).abs() > 1e-2).float().mean() > 0.9
    assert 0 <= continuous.min() and continuous.max() < 2 * math.pi
    # both uniform: the mean phasor vanishes
    assert abs(torch.cos(continuous).mean()) < 0.05 and abs(torch.sin(continuous).mean()) < 0.05
