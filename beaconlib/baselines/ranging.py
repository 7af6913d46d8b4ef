"""Two-step ranging (seed 003 Sec. 5.3): per-beacon log-distance path loss fitted by least
squares, powers -> distances, then position by nonlinear least squares from a
bounding-box start. Needs one beacon per channel (each channel power is one beacon's)."""

from __future__ import annotations

import numpy as np

from beaconlib import interrupt
from beaconlib.errors import BeaconLabError
from beaconlib.sim.layouts import Placement


def check_one_beacon_per_channel(placement: Placement) -> None:
    counts = np.bincount(placement.channel, minlength=placement.channels)
    if (counts != 1).any():
        bad = int(np.argmax(counts != 1))
        raise BeaconLabError(
            "placement",
            f"ranging needs exactly one beacon per channel; channel {bad} has {int(counts[bad])}",
        )


def multilaterate(
    beacons: np.ndarray, distances: np.ndarray, iterations: int = 30, bounds=None
) -> np.ndarray:
    """Batched Levenberg-Marquardt for argmin_p sum_b (|p - z_b| - d_b)^2.

    beacons (B, 2), distances (N, B) -> (N, 2). Starts at the centre of the bounding box
    intersection of [z_b - d_b, z_b + d_b]."""
    lo = (beacons[None] - distances[..., None]).max(1)
    hi = (beacons[None] + distances[..., None]).min(1)
    p = np.where(lo <= hi, (lo + hi) / 2, beacons.mean(0))
    damping = np.full(len(p), 1e-3)
    cost = _cost(p, beacons, distances)
    for _ in range(iterations):
        interrupt.check()
        diff = p[:, None, :] - beacons[None]  # (N, B, 2)
        rng = np.maximum(np.linalg.norm(diff, axis=-1), 1e-9)
        r = rng - distances
        J = diff / rng[..., None]  # (N, B, 2)
        JtJ = np.einsum("nbi,nbj->nij", J, J)
        Jtr = np.einsum("nbi,nb->ni", J, r)
        A = JtJ + damping[:, None, None] * np.eye(2)
        step = np.linalg.solve(A, -Jtr[..., None])[..., 0]
        candidate = p + step
        if bounds is not None:
            candidate = np.clip(candidate, bounds[0], bounds[1])
        new_cost = _cost(candidate, beacons, distances)
        better = new_cost < cost
        p = np.where(better[:, None], candidate, p)
        cost = np.where(better, new_cost, cost)
        damping = np.where(better, damping * 0.3, damping * 10)
    return p


def _cost(p, beacons, distances):
    return ((np.linalg.norm(p[:, None, :] - beacons[None], axis=-1) - distances) ** 2).sum(1)


class RangingLocalizer:
    """``fit(powers, positions)`` fits ln P = a_b + s_b ln d per beacon; ``predict(powers)``."""

    def __init__(self, placement: Placement, bounds: tuple[np.ndarray, np.ndarray] | None = None):
        check_one_beacon_per_channel(placement)
        order = np.argsort(placement.channel)
        self.beacons = placement.positions[order]  # row c = the beacon on channel c
        self.bounds = bounds

    def fit(self, powers: np.ndarray, positions: np.ndarray) -> RangingLocalizer:
        d = np.linalg.norm(positions[:, None, :] - self.beacons[None], axis=-1)
        log_d = np.log(np.maximum(d, 1e-4))
        log_p = np.log(np.maximum(powers, 1e-12))
        self.coef_ = np.empty((len(self.beacons), 2))
        for b in range(len(self.beacons)):
            interrupt.check()
            A = np.stack([np.ones(len(d)), log_d[:, b]], 1)
            self.coef_[b] = np.linalg.lstsq(A, log_p[:, b], rcond=None)[0]
        return self

    def distances(self, powers: np.ndarray) -> np.ndarray:
        a, s = self.coef_[:, 0], self.coef_[:, 1]
        s = np.where(np.abs(s) < 1e-6, -1e-6, s)
        return np.exp((np.log(np.maximum(powers, 1e-12)) - a) / s)

    def predict(self, powers: np.ndarray) -> np.ndarray:
        return multilaterate(self.beacons, self.distances(powers), bounds=self.bounds)
