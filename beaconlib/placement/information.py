"""What a set of beacons on channels tells about a receiver's position in the map's RF model:
the Fisher information per evaluation point, same-channel interference and walls included.

The receiver reads one power per channel: ``p_c = |n + sum_{l on c} a_l e^{i phi_l}|^2``
(seed 000's model, ``beaconlib.sim.propagation``), ``s_l = a_l^2 = P0 max(d, dmin)^-zeta
beta^walls``, phases uniform and unknown, ``n`` complex Gaussian with ``noise_std`` per
component. As in ``selection.rf_crlb`` the reading is replaced by a Gaussian of its exact
mean and variance:

    mean  = S + 2 sigma^2                               (S = sum of s_l on the channel)
    var   = S^2 - sum s_l^2 + 4 S sigma^2 + 4 sigma^4   (the random-phase cross terms)

so a channel that carries two beacons is noisier than either alone (the interference the
beacon layer learns to avoid), and one beacon alone gives ``selection.rf_crlb``'s bound
exactly. The Fisher information of the Gaussian about the position x is
``grad(mean) grad(mean)^T / var + grad(var) grad(var)^T / (2 var^2)``, summed over channels;
a channel whose mean reaches ``saturation`` is clamped and tells nothing. A Gaussian prior
with the map's spread (the information of always guessing the centre: ``12 / w^2``,
``12 / h^2``) is added, so the bound is finite with one beacon and never worse than chance
(the Bayesian CRLB, Van Trees' inequality). ``sqrt(trace(J^-1))`` bounds the RMSE at a
point; what the idealisation leaves out (the non-Gaussian power, saturation's edge) is said
in docs/implementation-notes.md."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from beaconlib import interrupt
from beaconlib.sim.geometry import count_crossings, crossing_eps, crossing_lattice
from beaconlib.sim.maps import FloorPlan, lattice_shape
from beaconlib.sim.propagation import RFModel

MAX_OBJECTIVE_POINTS = 1000  # evaluation points of the objective (a coarser lattice beyond)


@dataclass(frozen=True)
class SiteSignals:
    """Per (point, site): the mean power ``s`` (N, L) and its gradient in x ``g`` (N, L, 2)."""

    s: np.ndarray
    g: np.ndarray


def site_signals(points: np.ndarray, sites: np.ndarray, crossings: np.ndarray, rf: RFModel) -> SiteSignals:
    diff = points[:, None, :] - sites[None]
    d2 = (diff**2).sum(-1)
    d = np.sqrt(d2)
    s = rf.p0 * np.maximum(d, rf.dmin) ** -rf.zeta * rf.beta**crossings
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where((d > rf.dmin)[..., None], -rf.zeta * s[..., None] * diff / d2[..., None], 0.0)
    return SiteSignals(s, g)


def objective_lattice(plan: FloorPlan, step: float, offset: float):
    """The points the objective averages over: the spec's evaluation lattice (``step``,
    ``offset``) where it holds at most ``MAX_OBJECTIVE_POINTS`` points, else a coarser
    lattice of cell centres that does; with its crossing counts to the candidate sites
    (``CrossingLattice``, cached on the plan)."""
    nx, ny = lattice_shape(plan.width, plan.height, step, offset)
    if nx * ny <= MAX_OBJECTIVE_POINTS:
        return crossing_lattice(plan, step, offset)
    coarse = math.sqrt(plan.width * plan.height / MAX_OBJECTIVE_POINTS)
    while math.prod(lattice_shape(plan.width, plan.height, coarse, coarse / 2)) > MAX_OBJECTIVE_POINTS:
        coarse *= 1.02
    return crossing_lattice(plan, coarse, coarse / 2)


class ChannelModel:
    """The information sums of the beacons placed so far, per channel, at every point, so
    that adding or removing one beacon costs one pass over the points."""

    def __init__(self, points: np.ndarray, rf: RFModel, channels: int, width: float, height: float):
        self.points, self.rf, self.channels = points, rf, channels
        n = len(points)
        self.sigma2 = rf.noise_std**2
        self.prior = np.array([12.0 / width**2, 12.0 / height**2])
        self.S = np.zeros((channels, n))
        self.Q = np.zeros((channels, n))
        self.G = np.zeros((channels, n, 2))
        self.H = np.zeros((channels, n, 2))

    def add(self, s: np.ndarray, g: np.ndarray, channel: int, sign: float = 1.0) -> None:
        """Add (``sign`` 1) or remove (-1) a beacon whose signals are ``s`` (N,), ``g`` (N, 2)."""
        self.S[channel] += sign * s
        self.Q[channel] += sign * s * s
        self.G[channel] += sign * g
        self.H[channel] += sign * s[:, None] * g

    def channel_information(self, S, Q, G, H) -> np.ndarray:
        """(..., N, 3): the (xx, xy, yy) Fisher entries of channels with sums S, Q (..., N)
        and G, H (..., N, 2)."""
        sig2 = self.sigma2
        var = np.maximum(S * S - Q, 0.0) + 4 * S * sig2 + 4 * sig2 * sig2
        grad_var = (2 * S + 4 * sig2)[..., None] * G - 2 * H
        a = 1.0 / var
        b = 0.5 / (var * var)
        saturated = (S + 2 * sig2) >= self.rf.saturation
        a = np.where(saturated, 0.0, a)
        b = np.where(saturated, 0.0, b)
        xx = a * G[..., 0] ** 2 + b * grad_var[..., 0] ** 2
        xy = a * G[..., 0] * G[..., 1] + b * grad_var[..., 0] * grad_var[..., 1]
        yy = a * G[..., 1] ** 2 + b * grad_var[..., 1] ** 2
        return np.stack([xx, xy, yy], -1)

    def information(self) -> np.ndarray:
        """(N, 3) total information (prior included) of what is placed."""
        per = self.channel_information(self.S, self.Q, self.G, self.H)
        total = per.sum(0)
        total[:, 0] += self.prior[0]
        total[:, 2] += self.prior[1]
        return total

    def per_channel(self) -> np.ndarray:
        return self.channel_information(self.S, self.Q, self.G, self.H)


def bound_per_point(info: np.ndarray) -> np.ndarray:
    """sqrt(trace(J^-1)) from (..., 3) entries (xx, xy, yy): the RMSE bound at each point."""
    det = info[..., 0] * info[..., 2] - info[..., 1] ** 2
    return np.sqrt((info[..., 0] + info[..., 2]) / np.maximum(det, 1e-300))


OBJECTIVES = ("a-optimal", "d-optimal", "p75")


def score(info: np.ndarray, objective: str) -> np.ndarray:
    """The objective (lower is better) of information (..., N, 3) over its points:
    ``a-optimal`` sqrt(mean trace J^-1) (the RMSE bound, map units), ``d-optimal`` the
    geometric mean of the error ellipse's size, det(J)^(-1/4) (map units), ``p75`` the 75th
    percentile of the per-point bound (map units)."""
    if objective == "a-optimal":
        det = info[..., 0] * info[..., 2] - info[..., 1] ** 2
        return np.sqrt(((info[..., 0] + info[..., 2]) / np.maximum(det, 1e-300)).mean(-1))
    if objective == "d-optimal":
        det = info[..., 0] * info[..., 2] - info[..., 1] ** 2
        return np.exp(-0.25 * np.log(np.maximum(det, 1e-300)).mean(-1))
    if objective == "p75":
        return np.quantile(bound_per_point(info), 0.75, axis=-1)
    raise ValueError(f"unknown objective {objective!r}; one of {OBJECTIVES}")


def crossings_to(points: np.ndarray, positions: np.ndarray, plan: FloorPlan, chunk: int = 512) -> np.ndarray:
    """Walls crossed from each point to each position, (N, B) int."""
    out = np.zeros((len(points), len(positions)), dtype=np.int64)
    if len(positions) == 0:
        return out
    eps = crossing_eps(plan)
    sites = torch.as_tensor(np.asarray(positions, dtype=np.float64))
    for start in range(0, len(points), chunk):
        interrupt.check()
        part = torch.as_tensor(points[start : start + chunk])
        out[start : start + chunk] = count_crossings(part, sites, plan.walls, eps).numpy()
    return out


def placement_bound(plan: FloorPlan, rf: RFModel, positions: np.ndarray, channel: np.ndarray, channels: int,
                    points: np.ndarray, objective: str = "a-optimal", crossings: np.ndarray | None = None) -> float:
    """The objective of beacons at ``positions`` on ``channel`` (the bound a placement
    predicts), from scratch."""
    model = ChannelModel(points, rf, channels, plan.width, plan.height)
    if len(positions):
        crossings = crossings_to(points, positions, plan) if crossings is None else crossings
        sig = site_signals(points, np.asarray(positions, dtype=np.float64), crossings, rf)
        for j, c in enumerate(np.asarray(channel, dtype=np.int64)):
            model.add(sig.s[:, j], sig.g[:, j], int(c))
    return float(score(model.information(), objective))


def chance_rmse(plan: FloorPlan, points: np.ndarray) -> float:
    """The RMSE of always answering the centre of the evaluated points (the best constant
    answer in squared error): what a placement that tells nothing reaches."""
    centre = points.mean(0)
    return math.sqrt(float(((points - centre) ** 2).sum(-1).mean()))


MAX_CONFUSION_POINTS = 350  # points of the ambiguity term (every k-th objective point)
CONFUSION_RADIUS = 2.5  # in confusion-point spacings: nearer confusions are the bound's part


class Confusion:
    """The global part of the error the local bound cannot see: a receiver mistaken for one
    far away whose channel readings look alike (same-channel beacons in two corners, weak
    signals everywhere far from the beacons).

    Over a subset of the objective points, each channel reading is the Gaussian of
    ``ChannelModel``; how alike two points' readings are is their Bhattacharyya coefficient
    ``BC(x, x') = prod_c sqrt(2 sd_c sd'_c / (var_c + var'_c)) exp(-(m_c - m'_c)^2 /
    (4 (var_c + var'_c)))``, and ``ambiguity(x) = sum_x' BC |x - x'|^2 / sum_x' BC`` over the
    points ``x'`` farther than ``CONFUSION_RADIUS`` spacings (the near ones are the bound's).
    The per-channel log-coefficients are kept, so a candidate beacon costs one channel's
    (N x N) pass. On map 1 with 16 beacons, swaps that minimise mean(bound^2 + ambiguity)
    took the kNN localizer's RMSE from 0.096 (the bound alone) to 0.045, where a grid gives
    0.078 (docs/benchmarks.md, placement.py)."""

    def __init__(self, model: ChannelModel, stride: int):
        self.model, self.index = model, np.arange(0, len(model.points), stride)
        pts = model.points[self.index]
        self.dist2 = ((pts[:, None] - pts[None]) ** 2).sum(-1)
        spacing = np.sqrt(np.sort(self.dist2, 1)[:, 1].mean()) if len(pts) > 1 else 1.0
        self.far = self.dist2 > (CONFUSION_RADIUS * spacing) ** 2
        self.terms = np.stack([self._term(model.S[c], model.Q[c]) for c in range(model.channels)])

    @classmethod
    def of(cls, model: ChannelModel) -> Confusion:
        return cls(model, max(1, -(-len(model.points) // MAX_CONFUSION_POINTS)))

    def _term(self, S: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """One channel's log-coefficients (N, N) from its sums at every objective point."""
        sig2 = self.model.sigma2
        S, Q = S[self.index], Q[self.index]
        mean = np.minimum(S + 2 * sig2, self.model.rf.saturation)
        var = np.maximum(S * S - Q, 0.0) + 4 * S * sig2 + 4 * sig2 * sig2
        total = var[:, None] + var[None, :]
        return 0.5 * np.log(2 * np.sqrt(var[:, None] * var[None, :]) / total) \
            - (mean[:, None] - mean[None, :]) ** 2 / (4 * total)

    def refresh(self, channel: int) -> None:
        self.terms[channel] = self._term(self.model.S[channel], self.model.Q[channel])

    def ambiguity(self, log_bc: np.ndarray) -> np.ndarray:
        w = np.exp(log_bc - log_bc.max(1, keepdims=True))
        return (w * self.dist2 * self.far).sum(1) / w.sum(1)

    def current(self) -> np.ndarray:
        return self.ambiguity(self.terms.sum(0))

    def with_channel(self, channel: int, S: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """The ambiguity per point were ``channel``'s sums ``S``, ``Q`` (all points)."""
        return self.ambiguity(self.terms.sum(0) - self.terms[channel] + self._term(S, Q))


def expected_error(bound2: np.ndarray, ambiguity: np.ndarray, objective: str) -> float:
    """The ambiguity-aware objective over the confusion points: sqrt(mean(bound^2 +
    ambiguity)) for ``a-optimal``, the 75th percentile of sqrt(bound^2 + ambiguity) for
    ``p75`` (map units)."""
    e2 = bound2 + ambiguity
    return float(np.sqrt(e2.mean())) if objective == "a-optimal" else float(np.quantile(np.sqrt(e2), 0.75))
