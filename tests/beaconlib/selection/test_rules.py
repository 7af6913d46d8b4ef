from __future__ import annotations

import numpy as np

from beaconlib.selection.crlb import (
    pair_terms,
    rss_constant,
)
from beaconlib.selection.rules import local_crlb_order, local_nearest_order


def test_local_orders_are_permutations_and_seeded():
    rng = np.random.default_rng(3)
    beacons, unknown = rng.uniform(0, 100, (10, 2)), np.array([50.0, 50.0])
    d = np.linalg.norm(beacons - unknown, axis=1)
    v, w = pair_terms(unknown, beacons)
    a = local_crlb_order(d, beacons, v, w, 100.0, rss_constant(), np.random.default_rng(7))
    b = local_crlb_order(d, beacons, v, w, 100.0, rss_constant(), np.random.default_rng(7))
    assert sorted(a.tolist()) == list(range(10)) and a.tolist() == b.tolist()
    # beacons with d >= r_tx never respond on their own: they come last
    far = np.where(d >= 100.0)[0]
    order = local_nearest_order(d, 100.0, np.random.default_rng(1))
    assert set(order[len(order) - len(far):].tolist()) == set(far.tolist())
