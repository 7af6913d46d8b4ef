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
from beaconlib.errors import BeaconLabError
from beaconlib.network.discs import DiscLocalizer
from beaconlib.network.kernels import signal_matrix, tier_kernels
from beaconlib.network.sensors import in_region, perturbed_grid, region_centre, unit_grid

__all__ = ["error_stats", "fine_localization", "run_network"]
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


def run_network(spec, plan=None, *, callback=None, resume=None, device=None) -> dict:
    """A ``network-localization`` spec (no floor plan; ``resume`` and ``device`` do not apply)."""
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
