"""Seed 003's signals and kernels: the simulated signal matrix s(x, x') over all N = n + m
sensors (Sec. 5) and the blocks of the three kernel tiers (Sec. 3.2) that the SVM uses.

The SVM needs only two blocks of the N x N kernel matrix: the training block K[:n, :n]
(base sensors against base sensors) and the test rows K[n:, :n] (each unknown sensor
against the base sensors, Eq. (3)). ``kernel_blocks`` computes just those, passing once
over the rows of S in chunks, so a large network (10,000 unknown sensors) never holds an
N x N matrix:

- first tier, (S + S^T)/2 + delta I: the training block plus delta on its diagonal, and
  the symmetrised cross block (delta I has no entry there). Only the training block has to
  be PSD for the SVM's problem to be convex, so the default delta is the smallest that
  makes it PSD: max(0, -lambda_min((S_BB + S_BB^T)/2)), one extreme eigenvalue of an
  n x n matrix;
- second tier, K = S S^T (the rows of S, the signals to all N sensors, are the features):
  S_B: S_B:^T and S_U: S_B:^T;
- third tier, exp(-gamma |Phi(x) - Phi(x')|^2) on those features, with the squared
  distances from the second-tier blocks and the feature norms."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from beaconlib import interrupt

__all__ = ["KernelBlocks", "SimulatedSignals", "kernel_blocks", "signal_matrix", "smallest_psd_shift"]

_ROW_ELEMENTS = 1_000_000  # row chunks of N x N passes hold about this many entries (8 MB)
_POLY_CAP = 1e3  # the polynomial model's cap on |x - x'|^-sigma


def _rows(n_rows: int, n_cols: int) -> Iterator[slice]:
    """Row slices of an n_rows x n_cols pass (checking for a stop between)."""
    step = max(1, _ROW_ELEMENTS // max(1, n_cols))
    for start in range(0, n_rows, step):
        interrupt.check()
        yield slice(start, min(start + step, n_rows))


class SimulatedSignals:
    """The simulated signal matrix S[i, j] = s(x_i, x_j) (Sec. 5.1: exp(-|x - x'|^2 / sigma)
    + N(0, tau), or the polynomial model |x - x'|^-sigma + N(0, tau)), produced row chunk by
    row chunk, in order. The noise is drawn row by row from ``rng``, so the chunks put
    together are the matrix of one draw of the whole; a generator is used up by one pass."""

    def __init__(self, positions: np.ndarray, model: str, sigma: float, tau: float, rng, degree: int = 2):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.model, self.sigma, self.tau, self.rng = model, sigma, tau, rng
        self.shape = (len(self.positions), len(self.positions))
        self._used = False
        self._diag = self._poly_diagonal() if model != "gaussian" else None

    def _clean(self, rows: slice, spare: np.ndarray | None = None) -> np.ndarray:
        """The noise-free rows; ``spare`` (same shape) is scratch space."""
        p = self.positions
        d2 = np.subtract(p[rows, 0, None], p[None, :, 0])  # coordinate by coordinate, in place:
        np.square(d2, out=d2)  # no (rows, N, 2) temporary
        t = np.subtract(p[rows, 1, None], p[None, :, 1], out=spare)
        d2 += np.square(t, out=t)
        if self.model == "gaussian":
            d2 /= -self.sigma
            return np.exp(d2, out=d2)
        with np.errstate(divide="ignore"):
            return np.minimum(np.where(d2 > 0, np.sqrt(d2) ** (-self.sigma), 0.0), _POLY_CAP)

    def _poly_diagonal(self) -> float:
        """The polynomial model has no value at distance 0: the diagonal takes the largest
        off-diagonal value (one pass over the distances, no noise drawn)."""
        best = 0.0
        for rows in _rows(*self.shape):
            best = max(best, float(self._clean(rows).max(initial=0.0)))
        return best

    def chunks(self) -> Iterator[tuple[slice, np.ndarray]]:
        if self._used:
            raise RuntimeError("the signal generator was used up by an earlier pass")
        self._used = True
        n = self.shape[0]
        spare = None
        for rows in _rows(*self.shape):
            if spare is None or len(spare) != rows.stop - rows.start:
                spare = np.empty((rows.stop - rows.start, n))
            block = self._clean(rows, spare)
            if self._diag is not None:
                idx = np.arange(rows.start, rows.stop)
                block[idx - rows.start, idx] = self._diag
            if self.tau > 0:  # tau * z, z ~ N(0, 1): the values of rng.normal(0, tau), drawn into scratch
                noise = self.rng.standard_normal(out=spare)
                noise *= self.tau
                block += noise
            yield rows, block


def _chunks(signals) -> Iterator[tuple[slice, np.ndarray]]:
    if isinstance(signals, SimulatedSignals):
        yield from signals.chunks()
        return
    S = np.asarray(signals, dtype=np.float64)
    if S.ndim != 2 or S.shape[0] != S.shape[1]:
        raise ValueError(f"expected a square signal matrix, got {S.shape}")
    for rows in _rows(*S.shape):
        yield rows, S[rows]


def signal_matrix(positions: np.ndarray, model: str, sigma: float, tau: float, rng, degree: int = 2) -> np.ndarray:
    """The whole N x N signal matrix (for small networks and for writing test data)."""
    return np.vstack([block for _, block in SimulatedSignals(positions, model, sigma, tau, rng, degree).chunks()])


def smallest_psd_shift(A: np.ndarray) -> tuple[float, float]:
    """(delta, lambda_min): the smallest delta >= 0 with (A + A^T)/2 + delta I PSD, from the
    lowest eigenvalue alone (LAPACK's subset driver, no full decomposition)."""
    sym = (A + A.T) / 2
    lam = float(eigh(sym, eigvals_only=True, subset_by_index=[0, 0], check_finite=False)[0])
    return max(0.0, -lam), lam


@dataclass
class KernelBlocks:
    train: np.ndarray  # (n, n) K[:n, :n]
    test: np.ndarray  # (N - n, n) K[n:, :n]
    delta: float | None = None  # the first tier's shift (added to the training diagonal)
    lambda_min: float | None = None  # lowest eigenvalue of the symmetrised training block
    gamma: float | None = None  # the third tier's width


def kernel_blocks(
    signals, n: int, kind: str, *, delta: float | None = None, gamma: float | None = None
) -> KernelBlocks:
    """The training block and the test rows of the chosen tier's kernel, from an N x N
    signal matrix or a ``SimulatedSignals`` (one pass over its rows). The first ``n``
    sensors are the base sensors. ``delta`` None: the smallest PSD shift of the first
    tier's training block; ``gamma`` None: the third tier's 1 / median squared feature
    distance between base sensors."""
    N = signals.shape[0]
    if not 0 < n < N:
        raise ValueError(f"need 0 < n < N, got n = {n}, N = {N}")
    base_rows = np.empty((n, N))  # S[:n, :]
    if kind == "first-tier":
        base_cols = np.empty((N, n))  # S[:, :n]
        for rows, block in _chunks(signals):
            base_cols[rows] = block[:, :n]
            if rows.start < n:
                base_rows[rows.start:min(rows.stop, n)] = block[: n - rows.start]
        lam = None
        if delta is None:
            delta, lam = smallest_psd_shift(base_rows[:, :n])
        train = (base_rows[:, :n] + base_rows[:, :n].T) / 2 + delta * np.eye(n)
        test = (base_cols[n:] + base_rows[:, n:].T) / 2
        return KernelBlocks(train, test, delta=float(delta), lambda_min=lam)
    if kind not in ("second-tier", "third-tier"):
        raise ValueError(f"unknown kernel {kind!r}")
    test = np.empty((N - n, n))
    norms = np.empty(N)  # |Phi(x_i)|^2 = K_ii
    for rows, block in _chunks(signals):
        norms[rows] = np.einsum("ij,ij->i", block, block)
        if rows.start < n:
            base_rows[rows.start:min(rows.stop, n)] = block[: n - rows.start]
        if rows.stop > n:  # the base rows came first: they are complete
            lo = max(rows.start, n)
            test[lo - n:rows.stop - n] = block[lo - rows.start:] @ base_rows.T
    interrupt.check()
    train = base_rows @ base_rows.T
    if kind == "second-tier":
        return KernelBlocks(train, test)
    sq_train = np.maximum(norms[:n, None] + norms[None, :n] - 2 * train, 0.0)
    np.fill_diagonal(sq_train, 0.0)
    sq_test = np.maximum(norms[n:, None] + norms[None, :n] - 2 * test, 0.0)
    if gamma is None:
        off = sq_train[~np.eye(n, dtype=bool)]
        off = off[off > 0]
        gamma = 1.0 / max(float(np.median(off)) if off.size else 1.0, 1e-12)
    return KernelBlocks(np.exp(-gamma * sq_train), np.exp(-gamma * sq_test), gamma=float(gamma))
