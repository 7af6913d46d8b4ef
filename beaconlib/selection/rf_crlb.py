"""A Cramér–Rao bound for the map's own RF model (seed 000's propagation), walls crossed.

Seed 002's bound (``crlb``) is for log-normal shadowing: log-power with a constant noise in
dB. Walls subtract a constant number of dB wherever the count of walls crossed does not
change, so its gradient, and with it that bound, does not see the walls at all. In the
map's RF model the noise is added to the in-phase and quadrature field (``noise_std`` per
component), so a beacon behind walls is a weaker signal in the same noise and tells less.

``rf_crlb_map`` bounds an idealised version of that model: each beacon observed alone (a
channel of its own: no same-channel interference), no saturation, and the received power
p = |a e^{i phi} + n|^2 (phi unknown, n complex Gaussian with ``noise_std`` per component)
replaced by a Gaussian of the same mean s + 2 sigma^2 and variance 4 s sigma^2 + 4 sigma^4
(s = a^2 = P0 max(d, dmin)^-zeta beta^walls). For that observation the Fisher information
about s is 1/V + (dV/ds)^2 / (2 V^2), and about the position
F = sum_i I(s_i) grad(s_i) grad(s_i)^T with grad(s_i) = -zeta s_i (x - b_i) / d_i^2 (zero
within dmin; the wall count is piecewise constant). sqrt(trace(F^-1)) bounds the RMSE of
any unbiased estimator *of that idealised model*; it does not bound the full model's,
which has interference, saturation and a non-Gaussian power."""

from __future__ import annotations

import numpy as np
import torch

from beaconlib import interrupt
from beaconlib.sim.geometry import count_crossings, crossing_eps
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel


def power_information(s: np.ndarray, sigma: float) -> np.ndarray:
    """Fisher information about the signal power s of one Gaussian-approximated power reading."""
    variance = 4 * s * sigma**2 + 4 * sigma**4
    return 1.0 / variance + 0.5 * (4 * sigma**2) ** 2 / variance**2


def rf_fisher(points: np.ndarray, beacons: np.ndarray, crossings: np.ndarray, rf: RFModel) -> np.ndarray:
    """Fisher matrices (N, 2, 2) of the positions ``points`` from ``beacons`` whose walls
    crossed are ``crossings`` (N, B)."""
    diff = points[:, None, :] - beacons[None]  # x - b
    d2 = (diff**2).sum(-1)
    d = np.sqrt(d2)
    s = rf.p0 * np.maximum(d, rf.dmin) ** -rf.zeta * rf.beta**crossings
    with np.errstate(divide="ignore", invalid="ignore"):
        grad = np.where((d > rf.dmin)[..., None], -rf.zeta * s[..., None] * diff / d2[..., None], 0.0)
    weight = power_information(s, rf.noise_std)
    return np.einsum("nb,nbi,nbj->nij", weight, grad, grad)


def rf_crlb_map(plan: FloorPlan, beacons: np.ndarray, rf: RFModel, xs: np.ndarray, ys: np.ndarray,
                chunk: int = 1024) -> np.ndarray:
    """sqrt(CRLB) of the idealised RF model at every grid point, all beacons heard:
    (len(ys), len(xs)); inf where the Fisher matrix is singular."""
    gx, gy = np.meshgrid(xs, ys)
    points = np.stack([gx.ravel(), gy.ravel()], 1)
    beacons = np.asarray(beacons, dtype=np.float64)
    out = np.empty(len(points))
    eps = crossing_eps(plan)
    for start in range(0, len(points), chunk):
        interrupt.check()
        part = points[start : start + chunk]
        crossings = count_crossings(torch.tensor(part), beacons, plan.walls, eps).numpy()
        f = rf_fisher(part, beacons, crossings, rf)
        det = f[:, 0, 0] * f[:, 1, 1] - f[:, 0, 1] ** 2
        trace = f[:, 0, 0] + f[:, 1, 1]
        scale = np.maximum(np.abs(f).max(axis=(1, 2)), 1e-300)
        singular = det <= 1e-12 * scale**2
        out[start : start + chunk] = np.where(singular, np.inf, trace / np.where(singular, 1.0, det))
    return np.sqrt(out).reshape(len(ys), len(xs))
