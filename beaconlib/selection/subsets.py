"""The exhaustive optimum of seed 002: the subset of c beacons with the smallest CRLB.

``best_subset`` gives the subset itself for one size; ``min_crlb_by_size`` only the
minimum value for every size, which one pass over all 2^n subsets (bit masks, matmuls)
gives at once up to ``MAX_MASK_BEACONS`` beacons."""

from __future__ import annotations

import itertools
import math
from functools import cache

import numpy as np

from beaconlib import interrupt
from beaconlib.selection.crlb import crlb_subsets


@cache
def _cached_combinations(n: int, c: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(n), c)), dtype=np.int64).reshape(-1, c)


def combinations(n: int, c: int) -> np.ndarray:
    """All size-c subsets of range(n) as rows; small tables are cached."""
    if math.comb(n, c) <= 20_000:
        return _cached_combinations(n, c)
    return np.fromiter(itertools.chain.from_iterable(itertools.combinations(range(n), c)),
                       dtype=np.int64).reshape(-1, c)


def best_subset(v: np.ndarray, w: np.ndarray, c: int, a: float) -> tuple[np.ndarray, float]:
    """Exact argmin of the CRLB over all subsets of size c."""
    subsets = combinations(len(v), c)
    values = crlb_subsets(v, w, subsets, a)
    i = int(np.argmin(values))
    return subsets[i], float(values[i])


MAX_MASK_BEACONS = 16


def min_crlb_by_size(v: np.ndarray, w: np.ndarray, cs, a: float) -> dict[int, float]:
    """Exact minimum CRLB for every subset size in ``cs`` (sizes above n are skipped).

    Up to MAX_MASK_BEACONS beacons, one pass over all 2^n subsets (the batched search on a
    batch of one); above, an exhaustive search per size."""
    n = len(v)
    cs = [c for c in cs if c <= n]
    if n > MAX_MASK_BEACONS:
        out = {}
        for c in cs:
            interrupt.check()
            out[c] = float(_mask_crlbs(_subset_bits(n, combinations(n, c)), v, w, a).min())
        return out
    return {c: float(value[0]) for c, value in mask_min_crlbs(v[None], w[None], cs, a).items()}


@cache
def _masks_by_size(n: int):
    masks = np.arange(1, 1 << n, dtype=np.int64)
    bits = ((masks[:, None] >> np.arange(n)) & 1).astype(np.float64)
    size = bits.sum(1).astype(np.int64)
    order = np.argsort(size, kind="stable")
    bits, size = bits[order], size[order]
    i, j = np.triu_indices(n, 1)
    pairs = bits[:, i] * bits[:, j]  # which pairs each subset holds
    bounds = {c: (int(np.searchsorted(size, c)), int(np.searchsorted(size, c, side="right")))
              for c in range(1, n + 1)}
    return bits, pairs, (i, j), bounds


def mask_min_crlbs(v: np.ndarray, w: np.ndarray, cs, a: float, chunk: int = 512) -> dict[int, np.ndarray]:
    """Exact minimum CRLB over all subsets of each size in ``cs`` for a batch of trials
    (v (T, n), w (T, n, n), n <= MAX_MASK_BEACONS): all 2^n subsets at once, numerators and
    pair sums are two matrix products. Returns (T,) per size."""
    trials, n = v.shape
    if n > MAX_MASK_BEACONS:
        raise ValueError(f"at most {MAX_MASK_BEACONS} beacons for the 2^n table, got {n}")
    bits, pairs, (i, j), bounds = _masks_by_size(n)
    cs = [c for c in cs if c <= n]
    out = {c: np.empty(trials) for c in cs}
    for s in range(0, trials, chunk):
        interrupt.check()
        num = bits @ v[s : s + chunk].T  # (subsets, T)
        den = pairs @ w[s : s + chunk, i, j].T
        with np.errstate(divide="ignore", invalid="ignore"):
            value = np.where(den > 0, num / (a * den), np.inf)
        for c in cs:
            lo, hi = bounds[c]
            out[c][s : s + chunk] = value[lo:hi].min(0)
    return out


def _subset_bits(n: int, subsets: np.ndarray) -> np.ndarray:
    bits = np.zeros((len(subsets), n))
    bits[np.arange(len(subsets))[:, None], subsets] = 1.0
    return bits


def _mask_crlbs(bits: np.ndarray, v: np.ndarray, w: np.ndarray, a: float) -> np.ndarray:
    """CRLB of every subset given as a row of a 0/1 matrix (matmuls, no gathers)."""
    num = bits @ v
    den = 0.5 * ((bits @ w) * bits).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / (a * den), np.inf)
