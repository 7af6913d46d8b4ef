from __future__ import annotations

import numpy as np

from beaconlib.network.discs import DiscLocalizer


def test_disc_localizer_claims_points_near_their_disc_centres():
    rng = np.random.default_rng(4)
    pos = rng.random((600, 2))
    feats = np.hstack([pos, np.sin(3 * pos)])
    model = DiscLocalizer(discs_per_side=6, C=100.0, gamma=5.0).fit(feats, pos)
    test = rng.random((100, 2))
    err = np.linalg.norm(model.predict(np.hstack([test, np.sin(3 * test)])) - test, axis=1)
    assert err.mean() < 0.12  # uninformed guessing gives about 0.38
