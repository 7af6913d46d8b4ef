"""The seed-002 selection rules for one unknown, as response orders.

Each returns the beacons in the order they would be selected, so the subset for any c is
the first c of it (the local algorithms stop after c responses: the prefix is the same).
- ``global-crlb``: the exact best subset of size c (``subsets.best_subset``, per c);
- ``global-nearest``: the c nearest;
- ``local-nearest``: TDMA, each beacon responds with P = 1 - d / r_tx;
- ``local-crlb``: TDMA with the circle rule, the line-14 check and Eq. (9).
All beacons in range are assumed to overhear each other's responses (as the paper does).

TDMA (``tdma``): every beacon owns one slot of the frame (a random assignment, drawn once
per unknown and kept over the cycles). Cycle after cycle, each beacon that has not
answered yet decides in its slot whether to answer (Table 2, lines 10-27).
- ``"slot"`` (the default): it decides on every response heard before its slot, those of
  the earlier slots of the same cycle included, so line 14 and Eq. (9) act from the
  second response on, within the first cycle too;
- ``"cycle"``: it decides on the responses of the earlier cycles only (the whole cycle
  decides on the same heard set), the reading of this code before issue #13.
"""

from __future__ import annotations

import numpy as np

from beaconlib import interrupt
from beaconlib.selection.crlb import pair_terms

ALGORITHMS = ("global-crlb", "global-nearest", "local-nearest", "local-crlb")
TDMA_MODELS = ("slot", "cycle")
MAX_TDMA_CYCLES = 10_000


def nearest_order(d: np.ndarray) -> np.ndarray:
    return np.argsort(d, kind="stable")


def local_nearest_order(d: np.ndarray, r_tx: float, rng: np.random.Generator, limit: int | None = None,
                        tdma: str = "slot"):
    p = np.clip(1.0 - d / r_tx, 0.0, 1.0)
    return tdma_responses(len(d), rng, lambda waiting, heard: p[waiting], limit, tdma)[0]


def local_crlb_order(
    d: np.ndarray, beacons: np.ndarray, v: np.ndarray, w: np.ndarray, r_tx: float, a: float,
    rng: np.random.Generator, limit: int | None = None, tdma: str = "slot",
) -> np.ndarray:
    return tdma_responses(len(d), rng, local_crlb_probability(d, beacons, v, w, r_tx, a), limit, tdma)[0]


def local_crlb_probability(d: np.ndarray, beacons: np.ndarray, v: np.ndarray, w: np.ndarray, r_tx: float,
                           a: float):
    """``probability(waiting, heard)``: each waiting beacon's chance to answer when its
    slot comes, given the beacons it has heard (Table 2 of seed 002)."""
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


def tdma_responses(n: int, rng: np.random.Generator, probability, limit: int | None = None,
                   tdma: str = "slot") -> tuple[np.ndarray, np.ndarray]:
    """Simulate the TDMA frame slot by slot (module docstring). Returns the order of all
    n beacons and, per position, the cycle its response came in (-1: never answered,
    appended in index order). Stops once ``limit`` beacons have answered."""
    if tdma not in TDMA_MODELS:
        raise ValueError(f"tdma must be one of {TDMA_MODELS}, got {tdma!r}")
    limit = n if limit is None else min(limit, n)
    slots = rng.permutation(n)  # slots[s]: the beacon that owns slot s
    order: list[int] = []
    cycles: list[int] = []
    answered = np.zeros(n, dtype=bool)
    p = np.zeros(n)
    known = -1  # the number of responses ``p`` was computed for
    for cycle in range(MAX_TDMA_CYCLES):
        interrupt.check()
        if len(order) >= limit or answered.all():
            break
        start = list(order)  # what the whole cycle decides on in the cycle model
        for i in slots:
            if answered[i]:
                continue
            heard = order if tdma == "slot" else start
            if len(heard) != known:  # a beacon's probability only changes with what it heard
                waiting = np.flatnonzero(~answered)
                p[waiting] = probability(waiting, heard)
                known = len(heard)
            if rng.random() < p[i]:
                order.append(int(i))
                cycles.append(cycle)
                answered[i] = True
                if len(order) >= limit:
                    break
    rest = np.flatnonzero(~answered)  # never answered: appended in index order
    return (np.array(order + rest.tolist(), dtype=np.int64),
            np.array(cycles + [-1] * len(rest), dtype=np.int64))


def selection_orders(
    unknown: np.ndarray, beacons: np.ndarray, r_tx: float, a: float, rng: np.random.Generator,
    algorithms=ALGORITHMS, limit: int | None = None, tdma: str = "slot",
) -> dict[str, np.ndarray]:
    """Response order of each non-exhaustive algorithm (global-crlb is per c: best_subset)."""
    d = np.linalg.norm(beacons - unknown, axis=1)
    v, w = pair_terms(unknown, beacons)
    out = {}
    if "global-nearest" in algorithms:
        out["global-nearest"] = nearest_order(d)
    if "local-nearest" in algorithms:
        out["local-nearest"] = local_nearest_order(d, r_tx, rng, limit, tdma)
    if "local-crlb" in algorithms:
        out["local-crlb"] = local_crlb_order(d, beacons, v, w, r_tx, a, rng, limit, tdma)
    return out
