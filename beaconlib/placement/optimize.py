"""The placement engine: beacons on candidate sites and channels chosen to minimise the
information bound of ``placement.information`` (A-optimal, D-optimal or its P75).

1. **Greedy** over every (free site, channel) pair, one beacon at a time, each step taking
   the pair that lowers the objective most. With **lazy evaluation** a step re-evaluates
   pairs in the order of their last gains and stops once the best fresh gain beats the next
   stale one (Minoux's accelerated greedy). That is exact for a submodular objective; with
   same-channel interference a beacon can make a later one worth more, so it is a
   heuristic here, and ``lazy: false`` evaluates every pair at every step (the tests hold
   the two within 1 %).
2. **Swap local search**: each added beacon in turn (in an order drawn from the seed) is
   taken out and the best (site, channel) for it put back, while that lowers the objective;
   ``swap_passes`` passes at most. With ``ambiguity`` (the default, for ``a-optimal`` and
   ``p75``) the swaps minimise the expected error of ``information.Confusion`` instead:
   the bound plus the far confusions the bound cannot see (the 24 best pairs by the bound
   screened exactly). With ``robust`` they minimise the worst bound with any one beacon
   failed (the 32 best pairs screened exactly).
3. **Count or target**: ``count`` beacons are added; or the fewest whose objective meets
   ``target`` (at most ``count`` when given, else every site).

Locked beacons (already on the wall) are in the model from the start, never move, and their
sites are not offered. Everything is numpy in float64 on one thread's worth of work;
deterministic for a seed."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from beaconlib import interrupt
from beaconlib.placement.information import (
    ChannelModel,
    Confusion,
    bound_per_point,
    crossings_to,
    expected_error,
    score,
    site_signals,
)
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel

CHUNK_PAIRS = 256  # (site, channel) pairs evaluated per vectorised pass
ROBUST_SCREEN = 32  # pairs screened exactly by the robust objective per swap
AMBIGUITY_SCREEN = 24  # pairs screened exactly by the ambiguity-aware objective per swap
IMPROVEMENT = 1e-9  # relative: a swap must lower the objective by more than this


@dataclass
class Design:
    """The engine's answer: beacons (locked first), the objective's value and how it got there."""

    positions: np.ndarray  # (B, 2)
    channel: np.ndarray  # (B,)
    channels: int
    locked: int  # the first ``locked`` beacons were given
    objective: str
    value: float  # the final objective (map units): the expected error where ambiguity was on
    bound: float  # the final layout's information bound alone (the objective without ambiguity)
    robust_value: float | None  # the worst objective with one beacon failed, where asked
    # step, beacons, objective (the bound), expected (the ambiguity-aware value, where
    # computed), phase (0 greedy, 1 swap)
    trace: dict[str, list] = field(default_factory=dict)
    front: dict[str, list] = field(default_factory=dict)  # beacons -> objective of the greedy prefix
    gains: list[float] = field(default_factory=list)  # per added beacon: what adding it gained
    target_met: bool | None = None
    seconds: float = 0.0
    evaluations: int = 0  # (site, channel) pairs evaluated


class Engine:
    def __init__(self, plan: FloorPlan, rf: RFModel, channels: int, points: np.ndarray, site_crossings: np.ndarray,
                 objective: str = "a-optimal", locked: tuple[np.ndarray, np.ndarray] | None = None):
        self.plan, self.rf, self.channels, self.objective = plan, rf, channels, objective
        self.points = np.asarray(points, dtype=np.float64)
        sig = site_signals(self.points, plan.sites, np.asarray(site_crossings, dtype=np.float64), rf)
        self.s, self.g = sig.s, sig.g  # (N, L), (N, L, 2)
        self.model = ChannelModel(self.points, rf, channels, plan.width, plan.height)
        self.free = np.ones(plan.num_sites, dtype=bool)
        self.locked_pos = np.zeros((0, 2))
        self.locked_ch = np.zeros(0, dtype=np.int64)
        self.evaluations = 0
        self.members: list[list[tuple[str, int]]] = [[] for _ in range(channels)]  # what each channel carries
        if locked is not None and len(locked[0]):
            pos, ch = np.asarray(locked[0], dtype=np.float64), np.asarray(locked[1], dtype=np.int64)
            crossings = crossings_to(self.points, pos, plan).astype(np.float64)
            lsig = site_signals(self.points, pos, crossings, rf)
            for j, c in enumerate(ch):
                self.model.add(lsig.s[:, j], lsig.g[:, j], int(c))
                self.members[int(c)].append(("locked", j))
            # a locked beacon's site (within a hair) is taken
            d2 = ((plan.sites[:, None, :] - pos[None]) ** 2).sum(-1)
            self.free &= ~(d2.min(1) <= (1e-6 * max(plan.width, plan.height)) ** 2)
            self.locked_pos, self.locked_ch = pos, ch
            self.locked_sig = lsig
        self.placed: list[tuple[int, int]] = []  # (site, channel) added, in order
        self.confusion: Confusion | None = None  # the ambiguity term, once the swaps start

    def use_ambiguity(self) -> None:
        self.confusion = Confusion.of(self.model)

    def expected(self) -> float:
        """The ambiguity-aware objective of what is placed (``information.expected_error``)."""
        idx = self.confusion.index
        bound2 = bound_per_point(self.model.information()[idx]) ** 2
        return expected_error(bound2, self.confusion.current(), self.objective)

    def expected_with(self, site: int, channel: int) -> float:
        """``expected`` were the beacon (site, channel) added (nothing changes)."""
        m, idx = self.model, self.confusion.index
        s, g = self.s[:, site], self.g[:, site]
        S, Q, G, H = m.S[channel] + s, m.Q[channel] + s * s, m.G[channel] + g, m.H[channel] + s[:, None] * g
        per = m.per_channel()
        info = per.sum(0) - per[channel] + m.channel_information(S, Q, G, H)
        info[:, 0] += m.prior[0]
        info[:, 2] += m.prior[1]
        bound2 = bound_per_point(info[idx]) ** 2
        return expected_error(bound2, self.confusion.with_channel(channel, S, Q), self.objective)

    # -- the model ---------------------------------------------------------------------
    def value(self) -> float:
        return float(score(self.model.information(), self.objective))

    def add(self, site: int, channel: int) -> None:
        self.model.add(self.s[:, site], self.g[:, site], channel)
        if self.confusion is not None:
            self.confusion.refresh(channel)
        self.members[channel].append(("site", site))
        self.free[site] = False
        self.placed.append((site, channel))

    def remove(self, index: int) -> tuple[int, int]:
        site, channel = self.placed.pop(index)
        self.members[channel].remove(("site", site))
        self._rebuild(channel)
        self.free[site] = True
        return site, channel

    def _signals(self, member: tuple[str, int]) -> tuple[np.ndarray, np.ndarray]:
        kind, i = member
        return (self.locked_sig.s[:, i], self.locked_sig.g[:, i]) if kind == "locked" else (self.s[:, i], self.g[:, i])

    def _rebuild(self, channel: int, skip: tuple[str, int] | None = None) -> None:
        """A channel's sums afresh from what it carries (less ``skip``): subtracting a
        strong beacon's power from a sum would leave rounding behind."""
        m = self.model
        m.S[channel] = 0.0
        m.Q[channel] = 0.0
        m.G[channel] = 0.0
        m.H[channel] = 0.0
        for member in self.members[channel]:
            if member != skip:
                m.add(*self._signals(member), channel)
        if self.confusion is not None:
            self.confusion.refresh(channel)

    def candidates(self) -> np.ndarray:
        """(M, 2) every free (site, channel) pair, site-major."""
        sites = np.flatnonzero(self.free)
        return np.stack([np.repeat(sites, self.channels), np.tile(np.arange(self.channels), len(sites))], 1)

    def evaluate(self, pairs: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
        """The objective after adding each (site, channel) of ``pairs`` alone: (M,); over
        the objective points ``points`` (indices) only where given."""
        out = np.empty(len(pairs))
        if not len(pairs):
            return out
        m = self.model
        at = slice(None) if points is None else points
        per = m.per_channel()[:, at]  # (C, N, 3)
        total = per.sum(0)
        total[:, 0] += m.prior[0]
        total[:, 2] += m.prior[1]
        S, Q, G, H = m.S[:, at], m.Q[:, at], m.G[:, at], m.H[:, at]
        signals, gradients = self.s[at], self.g[at]
        for c in np.unique(pairs[:, 1]):
            rows = np.flatnonzero(pairs[:, 1] == c)
            base = total - per[c]
            for start in range(0, len(rows), CHUNK_PAIRS):
                interrupt.check()
                idx = rows[start : start + CHUNK_PAIRS]
                sites = pairs[idx, 0]
                s = signals[:, sites].T  # (k, N)
                g = gradients[:, sites].transpose(1, 0, 2)  # (k, N, 2)
                info = base + m.channel_information(S[c] + s, Q[c] + s * s, G[c] + g, H[c] + s[..., None] * g)
                out[idx] = score(info, self.objective)
        self.evaluations += len(pairs)
        return out

    def failure_values(self) -> np.ndarray:
        """The objective with each beacon (locked ones first, then the added) failed alone."""
        values = []
        everyone = [(("locked", j), int(c)) for j, c in enumerate(self.locked_ch)]
        everyone += [(("site", site), channel) for site, channel in self.placed]
        confusion, self.confusion = self.confusion, None  # the bound alone: no ambiguity refreshes
        for member, channel in everyone:
            self._rebuild(channel, skip=member)
            values.append(self.value())
            self._rebuild(channel)
        self.confusion = confusion
        return np.array(values)

    def robust_value(self) -> float:
        values = self.failure_values()
        return float(values.max()) if len(values) else self.value()

    # -- the search --------------------------------------------------------------------
    def greedy_step(self, stale: dict | None) -> tuple[int, int, float] | None:
        """The best pair to add now and the objective after it; ``stale``: the last gains
        of each pair (lazy evaluation), updated in place; None: full evaluation."""
        pairs = self.candidates()
        if not len(pairs):
            return None
        current = self.value()
        if stale is None or not stale:
            values = self.evaluate(pairs)
            if stale is not None:
                stale.update(zip(map(tuple, pairs.tolist()), (current - values).tolist(), strict=True))
            best = int(np.argmin(values))
            return int(pairs[best, 0]), int(pairs[best, 1]), float(values[best])
        keys = [tuple(p) for p in pairs.tolist()]
        bounds = np.array([stale.get(k, np.inf) for k in keys])
        order = np.argsort(-bounds, kind="stable")
        best_gain, best_pair, best_value = -np.inf, None, None
        for start in range(0, len(order), CHUNK_PAIRS):
            idx = order[start : start + CHUNK_PAIRS]
            values = self.evaluate(pairs[idx])
            gains = current - values
            for i, gain in zip(idx, gains, strict=True):
                stale[keys[i]] = float(gain)
            top = int(np.argmax(gains))
            if gains[top] > best_gain:
                best_gain, best_pair, best_value = float(gains[top]), pairs[idx[top]], float(values[top])
            following = order[start + CHUNK_PAIRS] if start + CHUNK_PAIRS < len(order) else None
            if following is None or best_gain >= bounds[following]:
                break
        return int(best_pair[0]), int(best_pair[1]), best_value

    def screen(self, n: int) -> np.ndarray:
        """The ``n`` free pairs that lower the bound most, the bound taken over the
        confusion points only (a third of the objective's: the screen ranks, the exact
        objective decides)."""
        pairs = self.candidates()
        values = self.evaluate(pairs, points=self.confusion.index)
        return pairs[np.argsort(values, kind="stable")[:n]]

    def swap_pass(self, rng: np.random.Generator, robust: bool, stale: dict | None, record) -> bool:
        """One pass of swaps over the added beacons; True when one moved."""
        improved = False
        for j in rng.permutation(len(self.placed)):
            j = int(j)
            ambiguous = self.confusion is not None and not robust
            before = self.robust_value() if robust else self.expected() if ambiguous else self.value()
            site, channel = self.remove(j)
            if ambiguous:
                screened = self.screen(AMBIGUITY_SCREEN)
                exact = [self.expected_with(int(a), int(c)) for a, c in screened]
                best = int(np.argmin(exact))
                new, best_value = (int(screened[best, 0]), int(screened[best, 1])), float(exact[best])
            elif robust:
                pairs = self.candidates()
                values = self.evaluate(pairs)
                exact = []
                screened = np.argsort(values, kind="stable")[:ROBUST_SCREEN]
                for i in screened:
                    self.add(int(pairs[i, 0]), int(pairs[i, 1]))
                    exact.append(self.robust_value())
                    self.remove(len(self.placed) - 1)
                best = int(screened[int(np.argmin(exact))])
                new, best_value = (int(pairs[best, 0]), int(pairs[best, 1])), float(min(exact))
            else:  # the best pair to put back, lazily: the last gains order the search
                found = self.greedy_step(stale)
                new, best_value = (found[0], found[1]), found[2]
            if new != (site, channel) and best_value < before - IMPROVEMENT * abs(before):
                chosen, improved = new, True
            else:
                chosen = (site, channel)
            self.add(*chosen)
            self.placed.insert(j, self.placed.pop())
            if chosen != (site, channel):
                record(1)
        return improved


def optimize(plan: FloorPlan, rf: RFModel, channels: int, points: np.ndarray, site_crossings: np.ndarray, *,
             count: int | None = None, target: float | None = None, objective: str = "a-optimal",
             robust: bool = False, lazy: bool = True, swap_passes: int = 3, seed: int = 0, ambiguity: bool = True,
             locked: tuple[np.ndarray, np.ndarray] | None = None) -> Design:
    """Add ``count`` beacons (or the fewest that meet ``target``, at most ``count``) to the
    ``locked`` ones; see the module's text."""
    if count is None and target is None:
        raise ValueError("optimize needs a count or a target")
    started = time.perf_counter()
    engine = Engine(plan, rf, channels, points, site_crossings, objective, locked)
    limit = int(engine.free.sum()) if count is None else min(count, int(engine.free.sum()))
    trace: dict[str, list] = {"step": [], "beacons": [], "objective": [], "expected": [], "phase": []}
    step = [0]

    def record(phase: int, value: float | None = None) -> None:
        trace["step"].append(step[0])
        trace["beacons"].append(len(engine.locked_ch) + len(engine.placed))
        trace["objective"].append(engine.value() if value is None else value)
        trace["expected"].append(engine.expected() if engine.confusion is not None else None)
        trace["phase"].append(phase)
        step[0] += 1

    record(0)
    front = {"beacons": [len(engine.locked_ch)], "objective": [engine.value()]}
    stale: dict | None = {} if lazy else None
    gains = []
    met = target is not None and engine.value() <= target
    while len(engine.placed) < limit and not met:
        chosen = engine.greedy_step(stale)
        if chosen is None:
            break
        before = engine.value()
        engine.add(chosen[0], chosen[1])
        after = engine.value()
        gains.append(before - after)
        record(0, after)
        front["beacons"].append(len(engine.locked_ch) + len(engine.placed))
        front["objective"].append(after)
        met = target is not None and after <= target
    rng = np.random.default_rng(seed)
    ambiguous = ambiguity and objective != "d-optimal" and not robust and bool(engine.placed)
    if ambiguous and swap_passes:
        engine.use_ambiguity()
        trace["expected"][-1] = engine.expected()  # where the swaps start from
    for _ in range(swap_passes):
        if not engine.placed or not engine.swap_pass(rng, robust, stale, record):
            break
    if engine.placed:  # what each added beacon gives now: the objective without it, less with it
        gains = (engine.failure_values()[len(engine.locked_ch):] - engine.value()).tolist()
    bound = engine.value()
    final = engine.expected() if engine.confusion is not None else bound
    if front["beacons"] and front["beacons"][-1] == len(engine.locked_ch) + len(engine.placed):
        front["objective"][-1] = bound  # the swapped layout's bound at the final count
    sites = [p[0] for p in engine.placed]
    positions = np.concatenate([engine.locked_pos, plan.sites[sites].reshape(-1, 2)])
    channel = np.concatenate([engine.locked_ch, np.array([p[1] for p in engine.placed], dtype=np.int64)])
    return Design(
        positions=positions,
        channel=channel,
        channels=channels,
        locked=len(engine.locked_ch),
        objective=objective,
        value=final,
        bound=bound,
        robust_value=engine.robust_value() if robust else None,
        trace=trace,
        front=front,
        gains=gains,
        target_met=None if target is None else bool(bound <= target),
        seconds=time.perf_counter() - started,
        evaluations=engine.evaluations,
    )
