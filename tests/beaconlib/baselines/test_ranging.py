from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from beaconlib.baselines.ranging import RangingLocalizer, multilaterate
from beaconlib.errors import BeaconLabError
from beaconlib.sim.layouts import Placement, make_placement
from beaconlib.sim.maps import load_map


def test_multilateration_recovers_a_position_from_exact_distances():
    beacons = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.7], [1.0, 0.7]])
    truth = np.array([[0.3, 0.2], [0.8, 0.6], [0.5, 0.35]])
    d = np.linalg.norm(truth[:, None] - beacons[None], axis=-1)
    assert np.allclose(multilaterate(beacons, d), truth, atol=1e-6)


def test_multilateration_agrees_with_scipy_on_noisy_distances():
    rng = np.random.default_rng(2)
    beacons = rng.random((6, 2))
    truth = rng.random((5, 2))
    d = np.linalg.norm(truth[:, None] - beacons[None], axis=-1) * rng.uniform(0.9, 1.1, (5, 6))
    ours = multilaterate(beacons, d, iterations=60)
    for i in range(5):
        ref = least_squares(lambda p, di=d[i]: np.linalg.norm(p - beacons, axis=1) - di, ours[i] + 0.01).x
        assert np.allclose(ours[i], ref, atol=1e-4)


def test_ranging_fits_the_path_loss_and_localizes():
    beacons = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.6], [0.9, 0.6]])
    placement = Placement(beacons, np.arange(4), 4)
    rng = np.random.default_rng(3)
    pos = rng.random((300, 2)) * [1.0, 0.7]
    powers = 6.25e-4 * np.linalg.norm(pos[:, None] - beacons[None], axis=-1) ** -2.0
    model = RangingLocalizer(placement).fit(powers, pos)
    assert np.allclose(model.coef_[:, 1], -2.0, atol=1e-6)
    assert np.allclose(model.predict(powers[:10]), pos[:10], atol=1e-4)


def test_ranging_rejects_shared_channels():
    plan = load_map("map1")
    with pytest.raises(BeaconLabError, match="one beacon per channel"):
        RangingLocalizer(make_placement(plan, layout="nbp:beacon9", channels=8))
