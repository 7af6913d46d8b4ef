import pytest
import torch

from beaconlib.errors import BeaconLabError
from beaconlib.nbp.beacon_layer import BeaconLayer, expected_beacon_fraction
from beaconlib.nbp.localizer import Localizer
from beaconlib.nbp.schedules import Schedule
from beaconlib.sim.layouts import handcrafted_layouts, make_placement
from beaconlib.sim.maps import load_map
from beaconlib.specs import parse_spec


def schedule(iterations: int, preset: str = "paper", **training) -> Schedule:
    return Schedule.from_spec(parse_spec({"training": {"preset": preset, "iterations": iterations, **training},
                                          "placement": {"regularizer": {"eta": 0.25}}}))


def test_paper_schedule_values():
    s = schedule(1_000_000)
    assert s.alpha(0) == 1.0
    assert s.alpha(1_000_000) == pytest.approx(126.0)
    assert s.alpha(500_000) == pytest.approx(1 + (125**0.5 / 1e6 * 500_000) ** 2)
    assert not s.hard(899_999) and s.hard(900_000)
    assert s.lam(0) == pytest.approx(0.2)
    assert s.lam(100_000) == pytest.approx(0.05)
    assert s.lam(250_000) == pytest.approx(0.2 * 0.25**2.5)


def test_schedules_scale_with_the_run_length():
    long, short = schedule(1_000_000), schedule(1000)
    for frac in (0.0, 0.3, 0.89, 0.95):
        assert long.alpha(int(frac * 1e6)) == pytest.approx(short.alpha(int(frac * 1000)))
        assert long.hard(int(frac * 1e6)) == short.hard(int(frac * 1000))
        assert long.lam(int(frac * 1e6)) == pytest.approx(short.lam(int(frac * 1000)))


def test_learning_rate_is_constant_unless_a_cosine_tail_is_asked_for():
    assert {schedule(1000).lr_factor(t) for t in (0, 500, 999, 1000)} == {1.0}
    s = schedule(1000, lr_decay_start=0.8)
    assert s.lr_factor(0) == s.lr_factor(800) == 1.0
    assert s.lr_factor(900) == pytest.approx(0.5)
    assert s.lr_factor(1000) == pytest.approx(0.0, abs=1e-12)
    tail = [s.lr_factor(t) for t in range(800, 1001, 10)]
    assert all(a > b for a, b in zip(tail, tail[1:], strict=False))


def test_softmax_layer_and_hard_argmax():
    layer = BeaconLayer(5, 3, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        layer.logits.copy_(torch.tensor([[5, 0, 0, 0], [0, 5, 0, 0], [0, 0, 0, 5], [5, 0, 0, 0], [0, 0, 5, 0.0]]))
    soft, probs = layer(1.0, hard=False)
    assert soft.shape == (5, 3) and torch.allclose(probs.sum(-1), torch.ones(5))
    hard, _ = layer(1.0, hard=True)
    assert hard.tolist() == [[0, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 0], [0, 1, 0]]
    assert layer.beacon_sites().tolist() == [1, 2, 4]
    # larger alpha -> peakier distributions
    assert layer.mean_entropy(100.0) < layer.mean_entropy(1.0)
    assert expected_beacon_fraction(probs).item() == pytest.approx(1 - probs[:, 0].mean().item())


@pytest.mark.parametrize("relaxation", ["gumbel-softmax", "straight-through"])
def test_relaxations_pass_gradients(relaxation):
    layer = BeaconLayer(10, 4, relaxation=relaxation, generator=torch.Generator().manual_seed(1))
    soft, _ = layer(2.0, hard=False, generator=torch.Generator().manual_seed(2))
    if relaxation == "straight-through":
        assert set(soft.detach().flatten().round(decimals=5).tolist()) <= {0.0, 1.0}  # hard forward
    (soft * torch.arange(4.0)).sum().backward()
    assert layer.logits.grad.abs().sum() > 0


def test_budget_places_exactly_k_beacons():
    layer = BeaconLayer(50, 4, budget=7, init_std=1.0, generator=torch.Generator().manual_seed(3))
    soft, _ = layer(1.0, hard=False)
    assert int((soft.detach().sum(-1) > 0.5).sum()) == 7
    assert len(layer.beacon_sites()) == 7
    soft.sum().backward()
    assert layer.logits.grad.abs().sum() > 0


def test_every_handcrafted_layout_loads():
    plan = load_map("map1")
    layouts = handcrafted_layouts()
    assert len(layouts) == 13
    for name, entry in layouts.items():
        p = make_placement(plan, layout=f"nbp:{name}", channels=entry["channels"])
        assert len(p) == entry["num_beacons"]
    assert len(make_placement(plan, layout="nbp:beacon9", channels=8)) == 544


def test_generators_and_snap():
    plan = load_map("map1")
    assert len(make_placement(plan, layout="grid", channels=8, count=24)) == 24
    per = make_placement(plan, layout="perimeter", channels=4, count=12)
    assert len(per) == 12 and sorted(set(per.channel.tolist())) == [0, 1, 2, 3]
    rnd = make_placement(plan, layout="random", channels=8, count=30, seed=4)
    assert len(rnd) == 30
    explicit = make_placement(plan, layout=None, channels=2, beacons=[{"x": 0.1, "y": 0.1, "channel": 1}], snap=True)
    assert explicit.positions[0].tolist() in plan.sites.tolist()
    with pytest.raises(BeaconLabError, match="channels"):
        make_placement(plan, layout="nbp:beacon9", channels=4)
    with pytest.raises(BeaconLabError, match="placement.beacons.0.channel"):
        make_placement(plan, layout=None, channels=2, beacons=[{"x": 0.1, "y": 0.1, "channel": 5}])


def test_paper_localizer_architecture():
    net = Localizer(8, width=1024, blocks=6)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 13
    assert linears[0].in_features == 8 and linears[1].in_features == 1024
    assert linears[2].in_features == 256 and linears[-1].out_features == 2
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    assert all(not b.affine and b.eps == 1e-4 and b.momentum == pytest.approx(0.01) for b in bns)
    assert net(torch.rand(4, 8)).shape == (4, 2)
