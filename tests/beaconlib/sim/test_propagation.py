from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from beaconlib.errors import BeaconLabError
from beaconlib.sim import propagation
from beaconlib.sim.geometry import count_crossings
from beaconlib.sim.maps import from_dict
from beaconlib.sim.propagation import PHASE_MODELS, PRESETS, RFModel, uniform_phases


@pytest.fixture
def wall_plan():
    return from_dict({"name": "w", "width": 1, "height": 1, "walls": [[0.5, 0, 0.5, 1], [0.6, 0, 0.6, 1]],
                      "sites": [[0.2, 0.5], [0.8, 0.5]]})


def test_amplitude_table_in_row_chunks(plan, monkeypatch):
    rf = RFModel()
    points = torch.rand((3000, 2), generator=torch.Generator().manual_seed(2))
    sites = torch.tensor(np.array(plan.sites), dtype=torch.float32)
    counts = count_crossings(points.double(), plan.sites, plan.walls)
    whole = rf.amplitudes_from(points, sites, counts)
    for elements in (4_000_000, 100_000, 625):  # 6400, 160 and the minimum of 64 rows a chunk
        monkeypatch.setattr(propagation, "_TABLE_CHUNK_ELEMENTS", elements)
        assert torch.equal(rf.amplitude_table(points, sites, counts), whole), elements
    few = sites[:8]  # few sites: cdist's direct path for <= 25 x 25, which short chunks would take
    whole = rf.amplitudes_from(points[:3010], few, counts[:3010, :8])
    monkeypatch.setattr(propagation, "_TABLE_CHUNK_ELEMENTS", 8 * 100)  # 100 rows, 10 left over
    assert torch.equal(rf.amplitude_table(points[:3010], few, counts[:3010, :8]), whole)


def test_presets_match_the_reference_constants():
    assert PRESETS["standard"]["beta"] == pytest.approx(math.exp(-1))
    assert PRESETS["thin-walls"]["beta"] == pytest.approx(math.exp(-0.2))
    assert PRESETS["high-noise"]["noise_std"] == 0.05
    assert RFModel("standard", noise_std=0.02).noise_std == 0.02


def test_single_beacon_power_without_noise(wall_plan):
    rf = RFModel("standard", noise_std=0.0)
    points = torch.tensor([[0.9, 0.5], [0.2, 0.9]], dtype=torch.float64)
    amps = rf.amplitudes(wall_plan, points)
    assignment = torch.tensor([[1.0]])
    power = rf.powers(amps[:, :1], assignment, torch.Generator().manual_seed(0))
    d = torch.tensor([0.7, 0.4])
    expected = 6.25e-4 * d ** -2.0 * torch.tensor([math.exp(-1) ** 2, 1.0])
    assert torch.allclose(power[:, 0], expected.float(), rtol=1e-5)


def test_dmin_and_saturation():
    plan = from_dict({"name": "o", "width": 1, "height": 1, "walls": [], "sites": [[0.5, 0.5]]})
    rf = RFModel("standard", noise_std=0.0)
    amps = rf.amplitudes(plan, torch.tensor([[0.5, 0.5]]))
    assert amps.item() == pytest.approx(math.sqrt(6.25e-4 / 0.001**2), rel=1e-5)
    assert rf.powers(amps, torch.ones(1, 1)).item() == 1.0  # saturated


def test_same_channel_interference_averages_to_the_sum_of_powers(wall_plan):
    rf = RFModel("standard", noise_std=0.0)
    point = torch.tensor([[0.4, 0.5]])
    amps = rf.amplitudes(wall_plan, point).repeat(20000, 1)
    gen = torch.Generator().manual_seed(3)
    power = rf.powers(amps, torch.ones(2, 1), gen)
    expected = (amps[0] ** 2).sum()
    assert power.mean().item() == pytest.approx(expected.item(), rel=0.03)
    assert power.std() > 0.1 * expected  # phases do interfere


@pytest.mark.parametrize("phases", PHASE_MODELS)
def test_soft_equals_hard_for_one_hot(wall_plan, phases):
    rf = RFModel("standard")
    amps = rf.amplitudes(wall_plan, torch.rand(50, 2, dtype=torch.float64))
    one_hot = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    soft = one_hot.clone().requires_grad_(True)
    hard_power = rf.powers(amps, one_hot, torch.Generator().manual_seed(5), phases)
    soft_power = rf.powers(amps, soft, torch.Generator().manual_seed(5), phases)
    assert torch.equal(hard_power, soft_power.detach())
    soft_power.sum().backward()
    assert soft.grad is not None and soft.grad.abs().sum() > 0  # differentiable in the assignment


def test_reproducible_with_a_generator(wall_plan):
    rf = RFModel("high-noise")
    amps = rf.amplitudes(wall_plan, torch.rand(10, 2, dtype=torch.float64))
    a = rf.powers(amps, torch.eye(2), torch.Generator().manual_seed(9))
    b = rf.powers(amps, torch.eye(2), torch.Generator().manual_seed(9))
    assert torch.equal(a, b)


def test_bad_overrides():
    with pytest.raises(BeaconLabError, match="propagation.gain"):
        RFModel("standard", gain=1.0)
    with pytest.raises(BeaconLabError, match="propagation.preset"):
        RFModel("underwater")
    with pytest.raises(BeaconLabError, match="propagation.p0"):
        RFModel("standard", p0=-1.0)


def test_phase_models_agree_in_distribution(wall_plan):
    """Both phase models give every channel the same power distribution: for a one-hot
    assignment they are the same model, and for a soft one the channel marginals match
    (only the correlation across channels differs)."""
    rf = RFModel("standard", noise_std=0.0)
    amps = rf.amplitudes(wall_plan, torch.tensor([[0.4, 0.5]])).repeat(40000, 1)
    soft = torch.tensor([[0.7, 0.3], [0.4, 0.6]])
    expected = (amps[0, :, None] ** 2 * soft**2).sum(0)  # E|sum_l w_l a_l e^(i phi_l)|^2
    for phases in PHASE_MODELS:
        power = rf.powers(amps, soft, torch.Generator().manual_seed(1), phases)
        assert torch.allclose(power.mean(0), expected.float(), rtol=0.03), phases
    shared = rf.powers(amps, soft, torch.Generator().manual_seed(2), "per-beacon")
    independent = rf.powers(amps, soft, torch.Generator().manual_seed(2), "per-channel")
    # shared phases correlate the two channels; independent ones do not
    assert torch.corrcoef(shared.T)[0, 1] > 0.3
    assert abs(torch.corrcoef(independent.T)[0, 1]) < 0.05


def test_chunked_powers_match_one_piece(wall_plan, monkeypatch):
    import beaconlib.sim.propagation as propagation

    rf = RFModel("standard")
    amps = rf.amplitudes(wall_plan, torch.rand(300, 2, dtype=torch.float64))
    whole = rf.powers(amps, torch.eye(2), torch.Generator().manual_seed(4))
    monkeypatch.setattr(propagation, "_CHUNK_ELEMENTS", 100)  # 25 samples per chunk
    chunked = rf.powers(amps, torch.eye(2), torch.Generator().manual_seed(4))
    assert torch.equal(whole, chunked)


def test_unknown_phase_model(wall_plan):
    with pytest.raises(ValueError, match="phase model"):
        RFModel().powers(torch.ones(1, 2), torch.eye(2), phases="per-sample")


def test_sliced_phases_are_uniform_in_every_slice_and_reproducible():
    phases = uniform_phases((250_001,), torch.Generator().manual_seed(5))
    assert phases.shape == (250_001,)
    assert torch.equal(phases, uniform_phases((250_001,), torch.Generator().manual_seed(5)))
    turns = torch.remainder(phases[:250_000].view(-1, 4), 2 * math.pi)
    for slot in range(4):  # each 16-bit slice of a word, the top one (15 bits) included
        share = torch.histc(turns[:, slot], bins=8, min=0, max=2 * math.pi) / len(turns)
        assert torch.allclose(share, torch.full((8,), 1 / 8), atol=0.006), slot
    phasor = torch.polar(torch.ones_like(phases), phases)
    assert abs(phasor.mean()) < 0.01
    assert (phasor.real**2).mean() == pytest.approx(0.5, abs=0.005)
    # consecutive phases are independent (no structure within a word)
    assert abs(torch.corrcoef(torch.cos(turns[:, :2]).T)[0, 1]) < 0.01


# -- floors (Seidel & Rappaport 1992: a floor attenuation factor per floor crossed) -----------
def _db(amplitudes: torch.Tensor) -> np.ndarray:
    return 20 * np.log10(amplitudes.double().numpy())


def test_two_floors_away_is_exactly_two_floor_factors_weaker(wall_plan):
    """The same plan geometry (walls crossed included), the receiver on floor 0 and the
    beacons on floors 0 and 2: the second is 2 x floor_db dB weaker, the first unchanged."""
    rf = RFModel("standard", floor_db=19.0)
    points = torch.tensor([[0.9, 0.5], [0.2, 0.9], [0.55, 0.3]], dtype=torch.float64)
    same = rf.amplitudes(wall_plan, points, floor=[0, 0, 0], site_floor=[0, 0])
    apart = rf.amplitudes(wall_plan, points, floor=[0, 0, 0], site_floor=[2, 2])
    assert np.allclose(_db(same) - _db(apart), 2 * 19.0, atol=1e-4)
    assert torch.equal(same, RFModel("standard").amplitudes(wall_plan, points))
    one_up = rf.amplitudes(wall_plan, points, floor=[1, 3, 1], site_floor=[2, 0])  # |1-2|, |1-0|; |3-2|, |3-0|
    crossed = np.array([[1, 1], [1, 3], [1, 1]])
    assert np.allclose(_db(same) - _db(one_up), 19.0 * crossed, atol=1e-4)


def test_heights_make_the_distance_three_dimensional():
    plan = from_dict({"name": "o", "width": 10, "height": 10, "walls": [], "sites": [[5.0, 5.0]]})
    rf = RFModel("standard", noise_std=0.0)
    amps = rf.amplitudes(plan, torch.tensor([[8.0, 5.0]]), height=[1.0], site_height=[5.0])  # 3-4-5
    assert amps.item() ** 2 == pytest.approx(6.25e-4 / 5.0**2, rel=1e-5)


def test_without_floors_the_model_is_the_one_floor_model_bit_for_bit(plan):
    """Every existing figure is the same for the same seed: the term is off without floors,
    at floor_db 0 (every preset's), and on one floor (0 floors crossed); the chunked table
    carries the floors."""
    points = torch.rand((500, 2), generator=torch.Generator().manual_seed(3))
    sites = torch.tensor(np.array(plan.sites), dtype=torch.float32)
    counts = count_crossings(points.double(), plan.sites, plan.walls)
    before = RFModel().amplitudes_from(points, sites, counts)
    assert RFModel().floor_db == 0.0 and "floor_db" not in RFModel().params()
    assert torch.equal(RFModel(floor_db=19.0).amplitudes_from(points, sites, counts), before)
    assert torch.equal(RFModel(floor_db=19.0).amplitudes_from(points, sites, counts, torch.zeros(len(sites))), before)
    assert torch.equal(RFModel().amplitudes_from(points, sites, counts, torch.ones(len(sites))), before)
    floors = torch.randint(0, 3, (500, len(sites)), generator=torch.Generator().manual_seed(4))
    whole = RFModel(floor_db=12.0).amplitudes_from(points, sites, counts, floors)
    assert not torch.equal(whole, before)
    assert torch.equal(RFModel(floor_db=12.0).amplitude_table(points, sites, counts, floors=floors), whole)


def test_bad_floor_factors():
    with pytest.raises(BeaconLabError) as err:
        RFModel(floor_db=-1.0)
    assert err.value.field == "propagation.floor_db"
    with pytest.raises(ValueError, match="both"):
        RFModel(floor_db=1.0).amplitudes(from_dict({"name": "o", "width": 1, "height": 1, "walls": [],
                                                    "sites": [[0.5, 0.5]]}), torch.zeros(1, 2), floor=[0])
