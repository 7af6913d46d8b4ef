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

from beaconlib import interrupt
from beaconlib.baselines.discs import DiscLocalizer
from beaconlib.errors import BeaconLabError
from beaconlib.sensors import H1, H2, in_region, perturbed_grid, region_centre, unit_grid

__all__ = ["H1", "H2", "error_stats", "fine_localization", "in_region", "perturbed_grid", "run_network",
           "signal_matrix", "tier_kernels", "unit_grid"]
_ROW_ELEMENTS = 2_000_000  # elementwise passes over (m + n)^2 matrices go in row chunks


def _rows(n: int):
    """Row slices of an n x n matrix for elementwise passes (checking for a stop between)."""
    step = max(1, _ROW_ELEMENTS // max(1, n))
    for start in range(0, n, step):
        interrupt.check()
        yield slice(start, start + step)


def signal_matrix(positions: np.ndarray, model: str, sigma: float, tau: float, rng, degree: int = 2):
    n = len(positions)
    clean = np.empty((n, n))
    for rows in _rows(n):  # elementwise: the chunks give the one-piece matrix
        d2 = ((positions[rows, None] - positions[None]) ** 2).sum(-1)
        if model == "gaussian":
            clean[rows] = np.exp(-d2 / sigma)
        else:
            with np.errstate(divide="ignore"):
                clean[rows] = np.minimum(np.where(d2 > 0, np.sqrt(d2) ** (-sigma), 0.0), 1e3)
    if model != "gaussian":
        np.fill_diagonal(clean, clean[np.isfinite(clean)].max())
    interrupt.check()
    return clean + rng.normal(0.0, tau, size=clean.shape) if tau > 0 else clean


def tier_kernels(S: np.ndarray, kind: str, delta: float = 1.0, gamma: float | None = None) -> np.ndarray:
    """The (m + n) x (m + n) kernel matrix of the chosen tier (all PSD)."""
    # the eigendecomposition and the matrix products are single LAPACK / BLAS calls (a
    # chunked product would not be bit-identical): stops are checked between them
    interrupt.check()
    if kind == "first-tier":
        K = (S + S.T) / 2 + delta * np.eye(len(S))
        # (S+S^T)/2 + delta I is PSD only for large enough delta; clip the spectrum so
        # the SVM sees a valid Gram matrix whatever delta was given
        vals, vecs = np.linalg.eigh(K)
        interrupt.check()
        return (vecs * np.maximum(vals, 0)) @ vecs.T
    linear = S @ S.T  # rows of S are feature vectors: signals to all sensors
    interrupt.check()
    if kind == "second-tier":
        return linear
    diag = np.diag(linear)
    sq = np.empty_like(linear)
    for rows in _rows(len(linear)):
        sq[rows] = np.maximum(diag[rows, None] + diag[None] - 2 * linear[rows], 0)
    if gamma is None:
        gamma = 1.0 / max(np.median(sq[sq > 0]), 1e-12)
    for rows in _rows(len(sq)):
        sq[rows] = np.exp(-gamma * sq[rows])
    return sq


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
    if net.study == "coarse":
        return _coarse(net, S, base, truth, started)
    n = len(base)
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


def _coarse(net, S: np.ndarray, base: np.ndarray, truth: np.ndarray | None, started: float) -> dict:
    """Sec. 5.1: which unknown sensors lie in the region. The region is centred on the
    simulated field, or for a measured signal matrix on the base sensors' bounding box.
    Errors against the truth where it is known (simulations); for measured data, which has
    no truth for the unknown sensors, what was predicted and the base sensors' training error."""
    n = len(base)
    centre = region_centre(net.field_size, None if truth is not None else base)
    K = tier_kernels(S, net.kernel, net.delta, net.gamma)
    labels = in_region(base, centre, net.region_radius)
    if labels.all() or not labels.any():
        raise BeaconLabError("network.region_radius", "the region holds all or none of the base sensors")
    svm = SVC(C=net.C, kernel="precomputed").fit(K[:n, :n], labels.astype(int))
    interrupt.check()
    predicted = svm.predict(K[n:, :n]).astype(bool)
    trained = svm.predict(K[:n, :n]).astype(bool)
    metrics = {"num_base_sensors": n, "num_unknown": len(predicted), "predicted_inside": int(predicted.sum()),
               "training_error": float((trained != labels).mean()), "support_vectors": int(len(svm.support_)),
               "region_centre_x": float(centre[0]), "region_centre_y": float(centre[1])}
    estimates = {"inside_predicted": predicted.tolist(), "base": base.tolist()}
    if truth is not None:
        inside = in_region(truth, centre, net.region_radius)
        wrong = int((predicted != inside).sum())
        metrics.update({"misclassified": wrong, "test_error": wrong / max(int(inside.sum()), 1),
                        "failure_rate": wrong / len(truth)})
        estimates["true"] = truth.tolist()
    return {"metrics": metrics, "placement": None, "error_map": None, "history": {},
            "estimates": estimates, "timing": {"study_seconds": time.perf_counter() - started}}
