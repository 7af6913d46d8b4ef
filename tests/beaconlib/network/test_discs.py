from __future__ import annotations

import numpy as np
import pytest

from beaconlib.network.discs import DiscLocalizer


def _data(seed=4, n=600):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 2))
    return pos, np.hstack([pos, np.sin(3 * pos)])


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
@pytest.mark.parametrize("intercept", [True, False])
def test_disc_localizer_claims_points_near_their_disc_centres(intercept):
    pos, feats = _data(n=600 if intercept else 300)
    model = DiscLocalizer(discs_per_side=6, C=100.0, gamma=5.0, intercept=intercept).fit(feats, pos)
    test = np.random.default_rng(5).random((100, 2))
    err = np.linalg.norm(model.predict(np.hstack([test, np.sin(3 * test)])) - test, axis=1)
    assert err.mean() < 0.12  # uninformed guessing gives about 0.38


def test_no_intercept_decision_is_the_kernel_sum_exactly():
    """f(x) = sum_i alpha_i y_i K(x_i, x): no bias, so the decision at a point is the sum
    itself, and a point the kernel does not see (a zero kernel row) gets exactly 0."""
    pos, _ = _data(n=80)
    rng = np.random.default_rng(6)
    K_train = np.exp(-8.0 * ((pos[:, None] - pos[None]) ** 2).sum(-1))
    test = rng.random((5, 2))
    K_test = np.exp(-8.0 * ((test[:, None] - pos[None]) ** 2).sum(-1))
    K_test = np.vstack([K_test, np.zeros(80)])
    model = DiscLocalizer(discs_per_side=4, radius=0.3, kernel="precomputed", intercept=False).fit(K_train, pos)
    decision = model.decision(K_test)
    inside = np.hypot(*(pos[:, None, :] - model.centres_[None]).transpose(2, 0, 1)) <= 0.3
    for col, j in enumerate(model.trained_):
        y = np.where(inside[:, j], 1.0, -1.0)
        alpha = model.alpha_[:, col]
        assert alpha.min() >= 0 and alpha.max() <= model.C
        for p in range(len(K_test)):
            expected = sum(alpha[i] * y[i] * K_test[p, i] for i in range(80) if alpha[i] != 0)
            assert decision[p, j] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert np.all(decision[-1, model.trained_] == 0.0)
    assert model.solver_["converged"]


def test_unclaimed_points_fall_back_as_asked():
    pos, _ = _data(n=50)
    K = np.exp(-8.0 * ((pos[:, None] - pos[None]) ** 2).sum(-1))
    far = np.zeros((1, 50))  # a point no disc claims (all decisions 0)
    for rule, expected in (("grid-centre", (pos.min(0) + pos.max(0)) / 2), ("largest-decision", None)):
        model = DiscLocalizer(discs_per_side=4, radius=0.3, kernel="precomputed", intercept=False,
                              unclaimed=rule).fit(K, pos)
        est, counts = model.estimate(model.decision(far))
        assert counts[0] == 0
        if expected is not None:
            assert np.allclose(est[0], expected)
        else:
            assert any(np.allclose(est[0], c) for c in model.centres_)
    with pytest.raises(ValueError):
        DiscLocalizer(unclaimed="nowhere")
