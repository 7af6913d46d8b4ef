from __future__ import annotations

import numpy as np

from beaconlib.sim.layouts import make_placement
from beaconlib.sim.maps import load_map


def test_grid_fingerprints_draw_each_point_independently():
    import torch

    from beaconlib.baselines.fingerprints import grid_fingerprints
    from beaconlib.sim.propagation import RFModel

    plan = load_map("map1")
    placement = make_placement(plan, layout="nbp:beacon6", channels=8)
    features, positions = grid_fingerprints(plan, RFModel(), placement, 0.05, 3, torch.Generator().manual_seed(0))
    points = len(positions) // 3
    assert features.shape == (3 * points, 8) and len(positions) == 3 * points
    np.testing.assert_array_equal(positions[:points], positions[2 * points:])  # the same grid, three draws
    assert not np.allclose(features[:points], features[points:2 * points])  # fresh phases and noise
