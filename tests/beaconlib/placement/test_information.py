from __future__ import annotations

import numpy as np

from beaconlib.placement.information import (
    ChannelModel,
    bound_per_point,
    chance_rmse,
    score,
    site_signals,
)
from beaconlib.selection.rf_crlb import rf_fisher
from beaconlib.sim.propagation import RFModel

RF = RFModel()
POINTS = np.stack(np.meshgrid(np.linspace(0.05, 0.95, 12), np.linspace(0.05, 0.65, 8)), -1).reshape(-1, 2)
BEACONS = np.array([[0.2, 0.2], [0.8, 0.3], [0.5, 0.6]])


def _model(channels, crossings=None):
    crossings = np.zeros((len(POINTS), len(BEACONS))) if crossings is None else crossings
    model = ChannelModel(POINTS, RF, max(channels) + 1, 1.0, 0.7)
    sig = site_signals(POINTS, BEACONS, crossings, RF)
    for j, c in enumerate(channels):
        model.add(sig.s[:, j], sig.g[:, j], c)
    return model


def test_a_beacon_alone_on_its_channel_gives_seed_002s_rf_bound():
    crossings = np.random.default_rng(0).integers(0, 3, (len(POINTS), len(BEACONS)))
    info = _model([0, 1, 2], crossings).information()
    info[:, 0] -= 12.0  # the prior (12 / w^2, 12 / h^2) is the only difference
    info[:, 2] -= 12.0 / 0.49
    expected = rf_fisher(POINTS, BEACONS, crossings, RF)
    clear = (site_signals(POINTS, BEACONS, crossings, RF).s < RF.saturation - 2 * RF.noise_std**2).all(1)
    assert 0.9 * len(POINTS) < clear.sum() < len(POINTS)  # a few points saturate: they tell nothing here
    np.testing.assert_allclose(info[clear, 0], expected[clear, 0, 0], rtol=1e-9)
    np.testing.assert_allclose(info[clear, 1], expected[clear, 0, 1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(info[clear, 2], expected[clear, 1, 1], rtol=1e-9)


def test_beacons_sharing_a_channel_tell_less_than_beacons_apart():
    apart = bound_per_point(_model([0, 1, 2]).information())
    shared = bound_per_point(_model([0, 0, 0]).information())
    assert (shared >= apart - 1e-12).all() and shared.mean() > 1.5 * apart.mean()


def test_walls_weaken_the_information():
    clear = score(_model([0, 1, 2]).information(), "a-optimal")
    walled = score(_model([0, 1, 2], np.full((len(POINTS), 3), 2.0)).information(), "a-optimal")
    assert walled > clear


def test_the_bound_never_exceeds_the_priors_and_nothing_placed_is_chance():
    nothing = ChannelModel(POINTS, RF, 2, 1.0, 0.7).information()
    prior_bound = np.sqrt(1 / 12 + 0.49 / 12)  # sqrt(trace(prior^-1)): the centre guess over the map
    np.testing.assert_allclose(bound_per_point(nothing), prior_bound)
    assert (bound_per_point(_model([0, 0, 1]).information()) <= prior_bound + 1e-12).all()
    assert abs(chance_rmse(None, POINTS) - np.sqrt(((POINTS - POINTS.mean(0)) ** 2).sum(-1).mean())) < 1e-12


def test_a_saturated_channel_tells_nothing():
    near = np.array([[0.5, 0.35]])
    model = ChannelModel(near, RF, 1, 1.0, 0.7)
    sig = site_signals(near, np.array([[0.5 + 0.01, 0.35]]), np.zeros((1, 1)), RF)  # s = 6.25 >> saturation 1
    model.add(sig.s[:, 0], sig.g[:, 0], 0)
    np.testing.assert_allclose(model.information(), [[12.0, 0.0, 12.0 / 0.49]])


def test_the_objectives_rank_more_information_lower():
    few, many = _model([0, 0, 0]).information(), _model([0, 1, 2]).information()
    for objective in ("a-optimal", "d-optimal", "p75"):
        assert score(many, objective) < score(few, objective)


def test_two_beacons_alike_in_opposite_corners_are_ambiguous_and_apart_in_channel_they_are_not():
    from beaconlib.placement.information import Confusion

    beacons = np.array([[0.1, 0.1], [0.9, 0.6]])

    def ambiguity(channels):
        model = ChannelModel(POINTS, RF, 2, 1.0, 0.7)
        sig = site_signals(POINTS, beacons, np.zeros((len(POINTS), 2)), RF)
        for j, c in enumerate(channels):
            model.add(sig.s[:, j], sig.g[:, j], c)
        return Confusion.of(model).current()

    shared, apart = ambiguity([0, 0]), ambiguity([0, 1])
    # on one channel a receiver by either beacon reads the same: confused with the far corner
    near = np.linalg.norm(POINTS - beacons[0], axis=1) < 0.15
    assert shared[near].mean() > 10 * apart[near].mean()
    assert shared.mean() > apart.mean()
