"""Cramér–Rao lower bound of RSS localization under log-normal shadowing (seed 002, Eq. 3).

sigma^2 = (1/a) * sum_i d_i^-2 / sum_{i<j} (d_perp,ij d_ij / (d_i^2 d_j^2))^2 with
a = (10 n_p / (sigma_dB ln 10))^2 — equivalently trace(F^-1) for the Fisher matrix
F = a * sum_i u_i u_i^T / d_i^2 (u_i the unit vector to beacon i)."""

from __future__ import annotations

import math

import numpy as np

from beaconlib import interrupt

PATH_LOSS_EXPONENT = 2.3
SIGMA_DB = 3.92


def rss_constant(n_p: float = PATH_LOSS_EXPONENT, sigma_db: float = SIGMA_DB) -> float:
    return (10.0 * n_p / (sigma_db * math.log(10.0))) ** 2


def crlb_closed_form(unknown: np.ndarray, beacons: np.ndarray, a: float | None = None) -> float:
    """Eq. (3) term by term, as printed (distances, distance to the line i-j)."""
    a = rss_constant() if a is None else a
    d = np.linalg.norm(beacons - unknown, axis=1)
    num = (d**-2).sum()
    den = 0.0
    for i in range(len(beacons)):
        for j in range(i + 1, len(beacons)):
            dij = np.linalg.norm(beacons[i] - beacons[j])
            if dij == 0:
                continue
            # distance from the unknown to the line through beacons i and j
            e, f = beacons[j] - beacons[i], unknown - beacons[i]
            cross = abs(e[0] * f[1] - e[1] * f[0])
            d_perp = cross / dij
            den += (d_perp * dij / (d[i] ** 2 * d[j] ** 2)) ** 2
    return float(num / den / a) if den > 0 else math.inf


def crlb_fisher(unknown: np.ndarray, beacons: np.ndarray, a: float | None = None) -> float:
    a = rss_constant() if a is None else a
    diff = beacons - unknown
    d2 = (diff**2).sum(1)
    u = diff / np.sqrt(d2)[:, None]
    fisher = a * np.einsum("bi,bj,b->ij", u, u, 1.0 / d2)
    if abs(np.linalg.det(fisher)) < 1e-300:
        return math.inf
    return float(np.trace(np.linalg.inv(fisher)))


def pair_terms(unknown: np.ndarray, beacons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-beacon ``v_i = d_i^-2`` and per-pair ``w_ij = sin^2(theta_ij) / (d_i^2 d_j^2)``,
    so that CRLB(S) = sum_S v / (a * sum_{i<j in S} w)."""
    diff = np.asarray(beacons, dtype=np.float64) - np.asarray(unknown, dtype=np.float64)
    d2 = (diff**2).sum(-1)
    cross = diff[..., :, None, 0] * diff[..., None, :, 1] - diff[..., :, None, 1] * diff[..., None, :, 0]
    w = cross**2 / (d2[..., :, None] ** 2 * d2[..., None, :] ** 2)
    return 1.0 / d2, w


def crlb_subsets(v: np.ndarray, w: np.ndarray, subsets: np.ndarray, a: float) -> np.ndarray:
    """CRLB of every subset (K, c) of beacon indices, vectorised."""
    num = v[subsets].sum(1)
    # w has a zero diagonal, so the full sum over ordered pairs is twice the i<j sum
    den = 0.5 * w[subsets[:, :, None], subsets[:, None, :]].sum((1, 2))
    with np.errstate(divide="ignore"):
        return np.where(den > 0, num / (a * np.maximum(den, 1e-300)), np.inf)


def crlb_map(
    beacons: np.ndarray, xs: np.ndarray, ys: np.ndarray, a: float | None = None, chunk: int = 2048
) -> np.ndarray:
    """sqrt(CRLB) at every grid point using all beacons: (len(ys), len(xs))."""
    a = rss_constant() if a is None else a
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    out = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        interrupt.check()
        diff = beacons[None] - pts[s : s + chunk, None]
        d2 = np.maximum((diff**2).sum(-1), 1e-12)
        f = a * np.einsum("nbi,nbj,nb->nij", diff, diff, 1.0 / d2**2)
        det = f[:, 0, 0] * f[:, 1, 1] - f[:, 0, 1] ** 2
        tr = f[:, 0, 0] + f[:, 1, 1]
        out[s : s + chunk] = np.where(det > 0, tr / np.maximum(det, 1e-300), np.inf)
    return np.sqrt(out).reshape(len(ys), len(xs))
