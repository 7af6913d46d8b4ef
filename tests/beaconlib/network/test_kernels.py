from __future__ import annotations

import numpy as np
import pytest

from beaconlib.network import kernels
from beaconlib.network.kernels import signal_matrix, tier_kernels


@pytest.mark.parametrize("kind", ["first-tier", "second-tier", "third-tier"])
@pytest.mark.parametrize("model", ["gaussian", "polynomial"])
def test_network_matrices_in_row_chunks(monkeypatch, kind, model):
    pos = np.random.default_rng(3).uniform(0, 10, (300, 2))
    whole_s = kernels.signal_matrix(pos, model, 2.0, 0.2, np.random.default_rng(4))
    whole_k = kernels.tier_kernels(whole_s, kind, delta=0.5)
    monkeypatch.setattr(kernels, "_ROW_ELEMENTS", 1000)
    s = kernels.signal_matrix(pos, model, 2.0, 0.2, np.random.default_rng(4))
    assert np.array_equal(s, whole_s)
    assert np.array_equal(kernels.tier_kernels(s, kind, delta=0.5), whole_k)


@pytest.mark.parametrize("kind", ["first-tier", "second-tier", "third-tier"])
def test_kernel_tiers_are_psd(kind):
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 10, (40, 2))
    S = signal_matrix(pos, "gaussian", 2.0, 0.2, rng)
    K = tier_kernels(S, kind, delta=0.5)
    assert np.allclose(K, K.T)
    assert np.linalg.eigvalsh(K).min() > -1e-8 * np.abs(K).max()
