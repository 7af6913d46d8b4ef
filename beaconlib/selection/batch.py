"""The seed-002 selection algorithms over a batch of trials at once (same beacon count n).

Equivalent to ``beaconlib.selection.rules`` trial by trial (same rules, same probabilities,
the same TDMA models; the random streams differ), but every response (slot model) or TDMA
cycle (cycle model), every prefix CRLB and the exhaustive optimum are array operations over
all trials, which is what makes the 10,000-trial Fig. 3 study take seconds."""

from __future__ import annotations

import numpy as np

from beaconlib import interrupt
from beaconlib.selection.rules import MAX_TDMA_CYCLES, TDMA_MODELS
from beaconlib.selection.subsets import MAX_MASK_BEACONS, mask_min_crlbs, min_crlb_by_size


def batch_orders(unknown: np.ndarray, beacons: np.ndarray, v: np.ndarray, w: np.ndarray, r_tx: float,
                 a: float, rng: np.random.Generator, algorithms, limit: int | None = None,
                 tdma: str = "slot") -> dict[str, np.ndarray]:
    """(T, n) response orders of the non-exhaustive algorithms for unknowns (T, 2) and
    beacons (T, n, 2); ``v``, ``w`` are their pair terms (T, n) and (T, n, n); ``tdma``
    the TDMA model (``rules``: "slot" or "cycle")."""
    d = np.linalg.norm(beacons - unknown[:, None], axis=-1)
    out = {}
    if "global-nearest" in algorithms:
        out["global-nearest"] = np.argsort(d, axis=1, kind="stable")
    if "local-nearest" in algorithms:
        p = np.clip(1.0 - d / r_tx, 0.0, 1.0)
        out["local-nearest"] = _tdma(d.shape, rng, lambda rows, heard, count: p[rows], limit, tdma)
    if "local-crlb" in algorithms:
        out["local-crlb"] = _tdma(d.shape, rng, local_crlb_probability(d, beacons, v, w, r_tx, a), limit, tdma)
    return out


def local_crlb_probability(d, beacons, v, w, r_tx, a):
    """Batched ``selection.local_crlb_probability``: ``probability(rows, heard, count)``
    for the trials ``rows`` with heard masks (len(rows), n) and their counts."""
    pair = np.linalg.norm(beacons[:, :, None] - beacons[:, None], axis=-1)
    n = d.shape[1]
    pair[:, np.arange(n), np.arange(n)] = np.inf
    circle = (pair >= d[:, :, None]).all(2)  # no other beacon within d_i of beacon i
    base = np.where(circle, 1.0, np.clip(1.0 - d / r_tx, 0.0, 1.0))

    def probability(rows: np.ndarray, heard: np.ndarray, count: np.ndarray) -> np.ndarray:
        v_, w_, base_ = v[rows], w[rows], base[rows]
        h = heard.astype(np.float64)
        num_h = (h * v_).sum(1)
        towards = np.einsum("ti,tij->tj", h, w_)  # sum over heard beacons of w[heard, j]
        den_h = 0.5 * (towards * h).sum(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            with_i = np.where(den_h[:, None] + towards > 0,
                              (num_h[:, None] + v_) / (a * (den_h[:, None] + towards)), np.inf)
            without = np.where(den_h > 0, num_h / (a * den_h), np.inf)
            gain = np.where(with_i > 0, np.abs(1.0 - without[:, None] / with_i), 1.0)
        gain = np.where(np.isfinite(without)[:, None], gain, 1.0)
        # line 14: after one response, a beacon whose bound would stay above r_tx waits
        after_one = np.where(np.sqrt(with_i) > r_tx, 0.0, base_)
        return np.select([count[:, None] == 0, count[:, None] == 1], [base_, after_one], gain)

    return probability


def _tdma(shape, rng, probability, limit, tdma="slot"):
    if tdma == "slot":
        return _tdma_slots(shape, rng, probability, limit)
    if tdma == "cycle":
        return _tdma_cycles(shape, rng, probability, limit)
    raise ValueError(f"tdma must be one of {TDMA_MODELS}, got {tdma!r}")


def _tdma_slots(shape, rng, probability, limit):
    """The slot model for every trial at once, one response per step. Each beacon owns a
    random slot of the frame. Between two responses nothing a beacon hears changes, so a
    waiting beacon's probability is the same in each of its slots until the next response:
    its next answer would come in its first slot after the last response plus a geometric
    number of whole cycles, and the earliest of these over the waiting beacons is the next
    response. Redrawing them after every response is exact (the tries are independent and
    memoryless), and equals ``rules.tdma_responses`` slot by slot in distribution. Times
    count slots, cycle * n + slot; a trial stops at ``limit`` responses, or when no beacon
    would answer within MAX_TDMA_CYCLES; beacons that never answer follow in index order."""
    trials, n = shape
    limit = n if limit is None else min(limit, n)
    slot_of = rng.permuted(np.broadcast_to(np.arange(n), shape), axis=1)  # beacon j owns slot slot_of[t, j]
    heard = np.zeros(shape, dtype=bool)
    count = np.zeros(trials, dtype=np.int64)
    horizon = MAX_TDMA_CYCLES * n
    rank = np.broadcast_to(horizon + 1 + np.arange(n), shape).copy()
    last = np.full(trials, -1, dtype=np.int64)  # time of the last response (-1: none yet)
    active = np.arange(trials)
    while len(active := active[count[active] < limit]):
        interrupt.check()
        was = heard[active]
        p = np.where(was, 0.0, probability(active, was, count[active]))
        cycle, slot = np.divmod(last[active], n)  # -1 -> cycle -1, slot n - 1
        own = slot_of[active]
        first = np.where(own > slot[:, None], cycle[:, None], cycle[:, None] + 1) * n + own
        u = 1.0 - rng.random(p.shape)  # (0, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            skipped = np.where(p >= 1.0, 0.0, np.floor(np.log(u) / np.log1p(-np.minimum(p, 1.0))))
        time = np.where(p > 0.0, first + n * skipped, np.inf)
        beacon = time.argmin(1)
        when = time[np.arange(len(active)), beacon]
        ok = when < horizon  # the others would wait past MAX_TDMA_CYCLES: they stop here
        rows, beacon, when = active[ok], beacon[ok], when[ok].astype(np.int64)
        heard[rows, beacon] = True
        rank[rows, beacon] = when
        count[rows] += 1
        last[rows] = when
        active = rows
    return np.argsort(rank, axis=1, kind="stable")


def _tdma_cycles(shape, rng, probability, limit):
    """The cycle model for every trial at once: a whole cycle decides on the heard set of
    its start. A responder's rank is its cycle plus a uniform slot, so sorting ranks orders
    responses by cycle and randomly within one (the same prefix distribution as fixed
    slots: decisions within a cycle do not depend on each other); beacons that never answer
    follow in index order. A trial stops once ``limit`` beacons answered."""
    trials, n = shape
    limit = n if limit is None else min(limit, n)
    heard = np.zeros(shape, dtype=bool)
    count = np.zeros(trials, dtype=np.int64)
    rank = np.full(shape, np.inf)
    active = np.arange(trials)
    for cycle in range(MAX_TDMA_CYCLES):
        interrupt.check()
        # only trials still waiting take part: a few slow ones (beacons near the edge of
        # range answer rarely) must not keep the whole batch cycling
        active = active[(count[active] < limit) & ~heard[active].all(1)]
        if len(active) == 0:
            break
        was = heard[active]
        answered = (rng.random((len(active), n)) < probability(active, was, count[active])) & ~was
        rank[active] = np.where(answered, cycle + rng.random((len(active), n)), rank[active])
        heard[active] = was | answered
        count[active] += answered.sum(1)
    rank = np.where(heard, rank, MAX_TDMA_CYCLES + 1 + np.arange(n) / n)
    return np.argsort(rank, axis=1, kind="stable")


def prefix_crlbs(v: np.ndarray, w: np.ndarray, orders: np.ndarray, a: float) -> np.ndarray:
    """(T, n): column c-1 is the CRLB of the first c beacons of each trial's order."""
    num = np.cumsum(np.take_along_axis(v, orders, 1), 1)
    ordered = np.take_along_axis(np.take_along_axis(w, orders[:, :, None], 1), orders[:, None, :], 2)
    den = 0.5 * np.diagonal(ordered.cumsum(1).cumsum(2), axis1=1, axis2=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / (a * den), np.inf)


def batch_min_crlbs(v: np.ndarray, w: np.ndarray, cs, a: float, chunk: int = 512) -> dict[int, np.ndarray]:
    """Exact minimum CRLB over all subsets of each size in ``cs``, per trial: (T,) each.
    All 2^n subsets at once (``selection.mask_min_crlbs``). Above MAX_MASK_BEACONS the
    2^n table would not fit: trial by trial, size by size."""
    trials, n = v.shape
    if n > MAX_MASK_BEACONS:
        per_trial = []
        for t in range(trials):
            interrupt.check()
            per_trial.append(min_crlb_by_size(v[t], w[t], cs, a))
        return {c: np.array([values[c] for values in per_trial]) for c in cs if c <= n}
    return mask_min_crlbs(v, w, cs, a, chunk)
