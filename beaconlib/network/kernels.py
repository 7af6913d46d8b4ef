"""Seed 003's signals and kernels: the simulated signal matrix s(x, x') over all m + n
sensors (Sec. 5) and the three kernel tiers built from it."""

from __future__ import annotations

import numpy as np

from beaconlib import interrupt

_ROW_ELEMENTS = 2_000_000  # elementwise passes over (m + n)^2 matrices go in row chunks


def _rows(n: int):
    """Row slices of an n x n matrix for elementwise passes (checking for a stop between)."""
    step = max(1, _ROW_ELEMENTS // max(1, n))
    for start in range(0, n, step):
        interrupt.check()
        yield slice(start, start + step)


def signal_matrix(positions: np.ndarray, model: str, sigma: float, tau: float, rng, degree: int = 2):
    n = len(positions)
    clean = np.empty((n, n))
    for rows in _rows(n):  # elementwise: the chunks give the one-piece matrix
        d2 = ((positions[rows, None] - positions[None]) ** 2).sum(-1)
        if model == "gaussian":
            clean[rows] = np.exp(-d2 / sigma)
        else:
            with np.errstate(divide="ignore"):
                clean[rows] = np.minimum(np.where(d2 > 0, np.sqrt(d2) ** (-sigma), 0.0), 1e3)
    if model != "gaussian":
        np.fill_diagonal(clean, clean[np.isfinite(clean)].max())
    interrupt.check()
    return clean + rng.normal(0.0, tau, size=clean.shape) if tau > 0 else clean


def tier_kernels(S: np.ndarray, kind: str, delta: float = 1.0, gamma: float | None = None) -> np.ndarray:
    """The (m + n) x (m + n) kernel matrix of the chosen tier (all PSD)."""
    # the eigendecomposition and the matrix products are single LAPACK / BLAS calls (a
    # chunked product would not be bit-identical): stops are checked between them
    interrupt.check()
    if kind == "first-tier":
        K = (S + S.T) / 2 + delta * np.eye(len(S))
        # (S+S^T)/2 + delta I is PSD only for large enough delta; clip the spectrum so
        # the SVM sees a valid Gram matrix whatever delta was given
        vals, vecs = np.linalg.eigh(K)
        interrupt.check()
        return (vecs * np.maximum(vals, 0)) @ vecs.T
    linear = S @ S.T  # rows of S are feature vectors: signals to all sensors
    interrupt.check()
    if kind == "second-tier":
        return linear
    diag = np.diag(linear)
    sq = np.empty_like(linear)
    for rows in _rows(len(linear)):
        sq[rows] = np.maximum(diag[rows, None] + diag[None] - 2 * linear[rows], 0)
    if gamma is None:
        gamma = 1.0 / max(np.median(sq[sq > 0]), 1e-12)
    for rows in _rows(len(sq)):
        sq[rows] = np.exp(-gamma * sq[rows])
    return sq
