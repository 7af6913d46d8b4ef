from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from beaconlib.network import kernels
from beaconlib.network.kernels import (
    SimulatedSignals,
    kernel_blocks,
    signal_matrix,
    smallest_psd_shift,
)


def _network(seed=0, n=25, m=60, tau=0.2, model="gaussian"):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 10, (n + m, 2))
    return pos, signal_matrix(pos, model, 2.0, tau, rng)


@pytest.mark.parametrize("model", ["gaussian", "polynomial"])
def test_signals_in_row_chunks_are_one_draw(monkeypatch, model):
    pos = np.random.default_rng(3).uniform(0, 10, (300, 2))
    whole = signal_matrix(pos, model, 2.0, 0.2, np.random.default_rng(4))
    # the definition, in one piece
    d2 = ((pos[:, None] - pos[None]) ** 2).sum(-1)
    if model == "gaussian":
        clean = np.exp(-d2 / 2.0)
    else:
        with np.errstate(divide="ignore"):
            clean = np.minimum(np.where(d2 > 0, np.sqrt(d2) ** -2.0, 0.0), 1e3)
        np.fill_diagonal(clean, clean.max())
    assert np.array_equal(whole, clean + np.random.default_rng(4).normal(0.0, 0.2, size=clean.shape))
    monkeypatch.setattr(kernels, "_ROW_ELEMENTS", 1000)
    assert np.array_equal(signal_matrix(pos, model, 2.0, 0.2, np.random.default_rng(4)), whole)


@pytest.mark.parametrize("kind", ["first-tier", "second-tier", "third-tier"])
def test_blocks_in_row_chunks(monkeypatch, kind):
    pos = np.random.default_rng(3).uniform(0, 10, (300, 2))
    whole = kernel_blocks(SimulatedSignals(pos, "gaussian", 2.0, 0.2, np.random.default_rng(4)), 37, kind)
    monkeypatch.setattr(kernels, "_ROW_ELEMENTS", 1000)  # chunks of 3 rows: one straddles row 37
    chunked = kernel_blocks(SimulatedSignals(pos, "gaussian", 2.0, 0.2, np.random.default_rng(4)), 37, kind)
    assert np.allclose(chunked.train, whole.train, rtol=1e-12, atol=1e-12)
    assert np.allclose(chunked.test, whole.test, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["first-tier", "second-tier", "third-tier"])
def test_blocks_are_those_of_the_whole_kernel_matrix(kind):
    """K[:n, :n] and K[n:, :n] of the tier's N x N matrix, as Sec. 3.2 defines it."""
    _, S = _network()
    n = 25
    blocks = kernel_blocks(S, n, kind, delta=0.3, gamma=0.05)
    if kind == "first-tier":
        K = (S + S.T) / 2 + 0.3 * np.eye(len(S))
    else:
        K = S @ S.T
        if kind == "third-tier":
            d = np.diag(K)
            K = np.exp(-0.05 * np.maximum(d[:, None] + d[None] - 2 * K, 0))
            np.fill_diagonal(K, 1.0)
    assert np.allclose(blocks.train, K[:n, :n], rtol=1e-10, atol=1e-10)
    assert np.allclose(blocks.test, K[n:, :n], rtol=1e-10, atol=1e-10)


def test_delta_is_the_smallest_psd_shift_of_the_training_block():
    _, S = _network(seed=1)
    n = 25
    blocks = kernel_blocks(S, n, "first-tier")
    sym = (S[:n, :n] + S[:n, :n].T) / 2
    lam = np.linalg.eigvalsh(sym)
    assert lam[0] < 0  # noisy signals: the symmetrised matrix is not PSD
    assert blocks.delta == pytest.approx(-lam[0], rel=1e-10) and blocks.lambda_min == pytest.approx(lam[0], rel=1e-10)
    assert np.linalg.eigvalsh(blocks.train)[0] == pytest.approx(0.0, abs=1e-10)  # PSD, just
    smaller = sym + (blocks.delta - 1e-6) * np.eye(n)
    assert np.linalg.eigvalsh(smaller)[0] < -5e-7  # any smaller delta leaves a negative eigenvalue
    # the test rows get no shift (delta I has no entry off the diagonal)
    assert np.array_equal(blocks.test, (S[n:, :n] + S[:n, n:].T) / 2)
    # smaller than the whole matrix's shift (interlacing): the paper's bound is not needed
    assert blocks.delta < -np.linalg.eigvalsh((S + S.T) / 2)[0]


def test_delta_is_zero_for_a_psd_signal_matrix_and_explicit_when_given():
    pos, _ = _network()
    A = np.exp(-((pos[:25, None] - pos[None, :25]) ** 2).sum(-1))  # a Gaussian kernel: PSD
    A += 1e-3 * np.eye(25)
    assert smallest_psd_shift(A)[0] == 0.0
    _, S = _network(seed=2)
    blocks = kernel_blocks(S, 25, "first-tier", delta=2.5)
    assert blocks.delta == 2.5 and blocks.lambda_min is None
    assert np.allclose(np.diag(blocks.train), np.diag(S)[:25] + 2.5)


@pytest.mark.parametrize("kind", ["second-tier", "third-tier"])
def test_feature_tiers_are_psd(kind):
    _, S = _network(seed=3)
    K = kernel_blocks(S, 25, kind).train
    assert np.allclose(K, K.T)
    assert np.linalg.eigvalsh(K).min() > -1e-8 * np.abs(K).max()


@pytest.mark.parametrize("kind", ["first-tier", "second-tier"])
def test_blocks_of_a_large_network_need_no_n_by_n_matrix(kind):
    """3,825 sensors (225 base): the whole matrix would take 117 MB; the pass holds the
    blocks (2 x 6.9 MB) and one chunk of rows."""
    base = np.stack(np.meshgrid(np.arange(15) + 0.5, np.arange(15) + 0.5), -1).reshape(-1, 2) * 10 / 15
    unknown = np.random.default_rng(0).uniform(0, 10, (3600, 2))
    signals = SimulatedSignals(np.vstack([base, unknown]), "gaussian", 1.0, 0.1, np.random.default_rng(1))
    whole = 8 * 3825**2
    tracemalloc.start()
    try:
        blocks = kernel_blocks(signals, 225, kind)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert blocks.test.shape == (3600, 225)
    assert peak < 0.5 * whole, f"peak {peak / 1e6:.0f} MB"
