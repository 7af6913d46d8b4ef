"""Kind ``network-localization``: seed 003's kernel-based localization of sensor networks.

Simulation (Sec. 5): an L x L field, n base sensors on a grid perturbed by N(0, L/(2 sqrt n)),
m unknown sensors on a grid; s(x, x') = exp(-|x - x'|^2 / sigma) + N(0, tau) (or the
polynomial model |x - x'|^-sigma + N(0, tau)) over all m + n sensors. Kernels:
first tier (S + S^T)/2 + delta I, second tier linear (features = signals to all sensors),
third tier Gaussian on those features. Coarse: classify the two-ellipse region of Sec. 5.1;
fine: the disc algorithm of Fig. 2. A real signal matrix (CSV) with base positions also works.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from sklearn.svm import SVC

from beaconlib.baselines.discs import DiscLocalizer
from beaconlib.errors import BeaconLabError

H1 = np.array([[2.0, -1.0], [-1.0, 1.0]])
H2 = np.array([[2.0, 1.0], [1.0, 1.0]])


def perturbed_grid(n: int, size: float, rng: np.random.Generator) -> np.ndarray:
    side = int(round(np.sqrt(n)))
    if side * side != n:
        raise BeaconLabError("network.base_sensors", "must be a perfect square (grid layout)")
    g = (np.arange(side) + 0.5) * size / side
    gx, gy = np.meshgrid(g, g)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    return pts + rng.normal(0.0, size / (2 * np.sqrt(n)), size=pts.shape)


def unit_grid(per_side: int, size: float) -> np.ndarray:
    g = (np.arange(per_side) + 0.5) * size / per_side
    gx, gy = np.meshgrid(g, g)
    return np.stack([gx.ravel(), gy.ravel()], 1)


def signal_matrix(positions: np.ndarray, model: str, sigma: float, tau: float, rng, degree: int = 2):
    d2 = ((positions[:, None] - positions[None]) ** 2).sum(-1)
    if model == "gaussian":
        clean = np.exp(-d2 / sigma)
    else:
        with np.errstate(divide="ignore"):
            clean = np.where(d2 > 0, np.sqrt(d2) ** (-sigma), 0.0)
        clean = np.minimum(clean, 1e3)
        np.fill_diagonal(clean, clean[np.isfinite(clean)].max())
    return clean + rng.normal(0.0, tau, size=clean.shape) if tau > 0 else clean


def tier_kernels(S: np.ndarray, kind: str, delta: float = 1.0, gamma: float | None = None) -> np.ndarray:
    """The (m + n) x (m + n) kernel matrix of the chosen tier (all PSD)."""
    if kind == "first-tier":
        K = (S + S.T) / 2 + delta * np.eye(len(S))
        # (S+S^T)/2 + delta I is PSD only for large enough delta; clip the spectrum so
        # the SVM sees a valid Gram matrix whatever delta was given
        vals, vecs = np.linalg.eigh(K)
        return (vecs * np.maximum(vals, 0)) @ vecs.T
    linear = S @ S.T  # rows of S are feature vectors: signals to all sensors
    if kind == "second-tier":
        return linear
    sq = np.diag(linear)[:, None] + np.diag(linear)[None] - 2 * linear
    sq = np.maximum(sq, 0)
    if gamma is None:
        gamma = 1.0 / max(np.median(sq[sq > 0]), 1e-12)
    return np.exp(-gamma * sq)


def in_region(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Sec. 5.1's region: inside both ellipses (x - v)^T H (x - v) <= R."""
    d = points - centre
    return (np.einsum("ni,ij,nj->n", d, H1, d) <= radius) & (np.einsum("ni,ij,nj->n", d, H2, d) <= radius)


def error_stats(est: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    err = np.linalg.norm(est - truth, axis=1)
    return {"mean_error": float(err.mean()), "median_error": float(np.median(err)),
            "std_error": float(err.std()), "rmse": float(np.sqrt((err**2).mean())),
            "max_error": float(err.max())}


def _read_csv(path: str, field: str) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise BeaconLabError(field, f"file not found: {path}")
    try:
        data = np.loadtxt(p, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise BeaconLabError(field, f"not a numeric CSV: {exc}") from None
    if not np.isfinite(data).all():
        raise BeaconLabError(field, "contains non-finite values")
    return data


def fine_localization(S, base_pos, kernel, *, discs_per_side, radius, C, delta, gamma):
    """Localize sensors n.. of S given the first n positions; returns estimates (m, 2)."""
    n = len(base_pos)
    K = tier_kernels(S, kernel, delta, gamma)
    model = DiscLocalizer(discs_per_side=discs_per_side, radius=radius, C=C, kernel="precomputed")
    model.fit(K[:n, :n], base_pos)
    return model.predict(K[n:, :n]), model


def run_network(spec, *, callback=None) -> dict:
    net = spec.network
    rng = np.random.default_rng(spec.seed)
    started = time.perf_counter()
    if net.signal_csv:
        S = _read_csv(net.signal_csv, "network.signal_csv")
        if net.base_positions_csv is None:
            raise BeaconLabError("network.base_positions_csv", "needed with signal_csv")
        base = _read_csv(net.base_positions_csv, "network.base_positions_csv")
        if S.shape[0] != S.shape[1] or base.shape[1] < 2 or len(base) >= len(S):
            raise BeaconLabError("network.signal_csv", "expected a square (m+n) matrix and n < m+n base rows")
        base = base[:, :2]
        truth = None
    else:
        base = perturbed_grid(net.base_sensors, net.field_size, rng)
        truth = unit_grid(net.unknown_per_side, net.field_size)
        S = signal_matrix(np.vstack([base, truth]), net.signal, net.sigma, net.tau, rng, net.poly_degree)
    n = len(base)
    if net.study == "coarse":
        centre = np.full(2, net.field_size / 2)
        K = tier_kernels(S, net.kernel, net.delta, net.gamma)
        labels = in_region(base, centre, net.region_radius)
        if labels.all() or not labels.any():
            raise BeaconLabError("network.region_radius", "the region holds all or none of the base sensors")
        svm = SVC(C=net.C, kernel="precomputed").fit(K[:n, :n], labels.astype(int))
        predicted = svm.predict(K[n:, :n]).astype(bool)
        inside = in_region(truth, centre, net.region_radius)
        wrong = int((predicted != inside).sum())
        metrics = {"misclassified": wrong, "test_error": wrong / max(int(inside.sum()), 1),
                   "failure_rate": wrong / len(truth), "support_vectors": int(len(svm.support_))}
        return {"metrics": metrics, "placement": None, "error_map": None, "history": {},
                "estimates": {"true": truth.tolist(), "inside_predicted": predicted.tolist()},
                "timing": {"study_seconds": time.perf_counter() - started}}
    est, model = fine_localization(S, base, net.kernel, discs_per_side=net.discs_per_side,
                                   radius=net.radius, C=net.C, delta=net.delta, gamma=net.gamma)
    metrics = {"num_base_sensors": n, "num_unknown": len(est), "discs": len(model.centres_),
               "disc_radius": model.radius_}
    estimates = {"estimated": est.tolist(), "base": base.tolist()}
    if truth is not None:
        metrics.update(error_stats(est, truth))
        estimates["true"] = truth.tolist()
    return {"metrics": metrics, "placement": None, "error_map": None, "history": {},
            "estimates": estimates, "timing": {"study_seconds": time.perf_counter() - started}}
