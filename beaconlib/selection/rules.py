"""The seed-002 selection rules for one unknown, as response orders.

Each returns the beacons in the order they would be selected, so the subset for any c is
the first c of it (the local algorithms stop after c responses: the prefix is the same).
- ``global-crlb``: the exact best subset of size c (``subsets.best_subset``, per c);
- ``global-nearest``: the c nearest;
- ``local-nearest``: TDMA cycles, each beacon responds with P = 1 - d / r_tx;
- ``local-crlb``: TDMA with the circle rule, the line-14 check and Eq. (9).
All beacons in range are assumed to overhear each other's responses (as the paper does).
"""

from __future__ import annotations

import numpy as np

from beaconlib import interrupt
from beaconlib.selection.crlb import pair_terms

ALGORITHMS = ("global-crlb", "global-nearest", "local-nearest", "local-crlb")
MAX_TDMA_CYCLES = 10_000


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
