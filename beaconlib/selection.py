"""Beacon selection algorithms of seed 002 for one unknown.

Each returns the beacons in the order they would be selected, so the subset for any c is
the first c of it (the local algorithms stop after c responses: the prefix is the same).
- ``global-crlb``: the exact best subset of size c (exhaustive search, per c);
- ``global-nearest``: the c nearest;
- ``local-nearest``: TDMA cycles, each beacon responds with P = 1 - d / r_tx;
- ``local-crlb``: TDMA with the circle rule, the line-14 check and Eq. (9).
All beacons in range are assumed to overhear each other's responses (as the paper does).
"""

from __future__ import annotations

import itertools
import math
from functools import cache

import numpy as np

from beaconlib import interrupt
from beaconlib.crlb import crlb_subsets, pair_terms

ALGORITHMS = ("global-crlb", "global-nearest", "local-nearest", "local-crlb")
MAX_TDMA_CYCLES = 10_000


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


def best_subsets(v: np.ndarray, w: np.ndarray, cs, a: float) -> dict[int, float]:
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
    return {c: float(value[0]) for c, value in mask_best_subsets(v[None], w[None], cs, a).items()}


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


def mask_best_subsets(v: np.ndarray, w: np.ndarray, cs, a: float, chunk: int = 512) -> dict[int, np.ndarray]:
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


def nearest_order(d: np.ndarray) -> np.ndarray:
    return np.argsort(d, kind="stable")


def local_nearest_order(d: np.ndarray, r_tx: float, rng: np.random.Generator, limit: int | None = None):
    p = np.clip(1.0 - d / r_tx, 0.0, 1.0)
    return _tdma(len(d), rng, lambda waiting, heard: p[waiting], limit)


def local_crlb_order(
    d: np.ndarray, beacons: np.ndarray, v: np.ndarray, w: np.ndarray, r_tx: float, a: float,
    rng: np.random.Generator, limit: int | None = None,
) -> np.ndarray:
    return _tdma(len(d), rng, local_crlb_probability(d, beacons, v, w, r_tx, a), limit)


def local_crlb_probability(d: np.ndarray, beacons: np.ndarray, v: np.ndarray, w: np.ndarray, r_tx: float,
                           a: float):
    """``probability(waiting, heard)``: each waiting beacon's chance to answer in the next
    TDMA cycle, given the beacons heard so far (Table 2 of seed 002)."""
    pair = np.linalg.norm(beacons[:, None] - beacons[None], axis=-1)
    np.fill_diagonal(pair, np.inf)
    # circle rule: no other beacon within distance d_i around beacon i -> respond at once
    circle = (pair >= d[:, None]).all(1)
    base = np.where(circle, 1.0, np.clip(1.0 - d / r_tx, 0.0, 1.0))

    def probability(waiting: np.ndarray, heard: list[int]) -> np.ndarray:
        if len(heard) == 0:
            return base[waiting]
        # incremental CRLB: numerator sum v, denominator sum of pair terms
        rows = w[heard]  # (H, n)
        num_h = v[heard].sum()
        den_h = 0.5 * rows[:, heard].sum()
        num_i = num_h + v[waiting]
        den_i = den_h + rows[:, waiting].sum(0)
        with np.errstate(divide="ignore", invalid="ignore"):
            with_i = np.where(den_i > 0, num_i / (a * den_i), np.inf)
        if len(heard) == 1:
            # line 14: too poor a bound with this beacon -> skip this cycle
            return np.where(np.sqrt(with_i) > r_tx, 0.0, base[waiting])
        without = num_h / (a * den_h) if den_h > 0 else np.inf
        if not np.isfinite(without):
            return np.ones(len(waiting))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(with_i > 0, np.abs(1.0 - without / with_i), 1.0)

    return probability


def _tdma(n: int, rng: np.random.Generator, probability, limit: int | None = None) -> np.ndarray:
    """Simulate TDMA cycles; responses within a cycle are ordered by random slot. Stops
    once ``limit`` beacons have answered (the rest follow in index order)."""
    limit = n if limit is None else min(limit, n)
    order: list[int] = []
    waiting = np.arange(n)
    for _ in range(MAX_TDMA_CYCLES):
        interrupt.check()
        if len(order) >= limit or len(waiting) == 0:
            break
        answered = rng.random(len(waiting)) < probability(waiting, order)
        responders = waiting[answered]
        rng.shuffle(responders)
        order.extend(responders.tolist())
        waiting = waiting[~answered]
    order.extend(waiting.tolist())  # never answered: appended in index order
    return np.array(order, dtype=np.int64)


def selection_orders(
    unknown: np.ndarray, beacons: np.ndarray, r_tx: float, a: float, rng: np.random.Generator,
    algorithms=ALGORITHMS, limit: int | None = None,
) -> dict[str, np.ndarray]:
    """Response order of each non-exhaustive algorithm (global-crlb is per c: best_subset)."""
    d = np.linalg.norm(beacons - unknown, axis=1)
    v, w = pair_terms(unknown, beacons)
    out = {}
    if "global-nearest" in algorithms:
        out["global-nearest"] = nearest_order(d)
    if "local-nearest" in algorithms:
        out["local-nearest"] = local_nearest_order(d, r_tx, rng, limit)
    if "local-crlb" in algorithms:
        out["local-crlb"] = local_crlb_order(d, beacons, v, w, r_tx, a, rng, limit)
    return out
