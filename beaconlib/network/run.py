"""Kind ``network-localization``: seed 003's kernel-based localization of sensor networks.

Simulation (Sec. 5): an L x L field; n base sensors on the exact grid (coarse study, Sec.
5.1) or on the grid perturbed by N(0, L/(2 sqrt n)) (fine-grained study, Sec. 5.2); m unknown
sensors on a grid; s(x, x') = exp(-|x - x'|^2 / sigma) + N(0, tau) (or the polynomial model
|x - x'|^-sigma + N(0, tau)) over all m + n sensors. Kernels (``kernels.kernel_blocks``, only
the blocks the SVM uses): first tier (S + S^T)/2 + delta I with the smallest delta that makes
the training block PSD, second tier linear (features = signals to all sensors), third tier
Gaussian on those features. The SVM: scikit-learn's SVC with its intercept (``intercept:
true``, the simulated studies' default), or the paper's literal f(x) = sum alpha_i y_i
K(x_i, x) with none (``intercept: false``). Coarse: classify the
two-ellipse region of Sec. 5.1; fine: the disc algorithm of Fig. 2. A real signal matrix
(CSV) with base positions also works.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from sklearn.svm import SVC

from beaconlib import interrupt
from beaconlib.errors import BeaconLabError
from beaconlib.network.discs import DiscLocalizer
from beaconlib.network.kernels import SimulatedSignals, kernel_blocks
from beaconlib.network.sensors import base_positions, in_region, region_centre, unit_grid
from beaconlib.network.svm import solve_no_bias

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


def fine_localization(signals, base_pos, kernel, *, discs_per_side, radius, C, delta, gamma,
                      intercept=False, unclaimed="largest-decision", area=None):
    """Localize sensors n.. of the signal matrix (array or ``SimulatedSignals``) given the
    first n positions; returns (estimates (m, 2), discs claiming each, model, kernel blocks)."""
    n = len(base_pos)
    K = kernel_blocks(signals, n, kernel, delta=delta, gamma=gamma)
    model = DiscLocalizer(discs_per_side=discs_per_side, radius=radius, C=C, kernel="precomputed",
                          intercept=intercept, unclaimed=unclaimed, area=area)
    model.fit(K.train, base_pos)
    est, counts = model.estimate(model.decision(K.test))
    return est, counts, model, K


def _kernel_metrics(K) -> dict:
    out = {}
    if K.delta is not None:
        out["delta"] = K.delta
    if K.lambda_min is not None:
        out["train_lambda_min"] = K.lambda_min
    if K.gamma is not None:
        out["third_tier_gamma"] = K.gamma
    return out


def _solver_metrics(solver: dict | None) -> dict:
    if not solver:
        return {}
    return {"solver_sweeps": solver["sweeps"], "solver_max_violation": solver["max_violation"],
            "solver_converged": int(solver["converged"])}


def run_network(spec, plan=None, *, callback=None, resume=None, device=None) -> dict:
    """A ``network-localization`` spec (no floor plan; ``resume`` and ``device`` do not apply)."""
    net = spec.network
    rng = np.random.default_rng(spec.seed)
    started = time.perf_counter()
    if net.signal_csv:
        signals = _read_csv(net.signal_csv, "network.signal_csv")
        if net.base_positions_csv is None:
            raise BeaconLabError("network.base_positions_csv", "needed with signal_csv")
        base = _read_csv(net.base_positions_csv, "network.base_positions_csv")
        if signals.shape[0] != signals.shape[1] or base.shape[1] < 2 or len(base) >= len(signals):
            raise BeaconLabError("network.signal_csv", "expected a square (m+n) matrix and n < m+n base rows")
        base = base[:, :2]
        truth = None
    else:
        base = base_positions(net.study, net.base_sensors, net.field_size, rng, net.base_noise, net.base_grid,
                              net.base_offset)
        truth = unit_grid(net.unknown_per_side, net.field_size)
        signals = SimulatedSignals(np.vstack([base, truth]), net.signal, net.sigma, net.tau, rng, net.poly_degree)
    if net.study == "coarse":
        return _coarse(net, signals, base, truth, started)
    n = len(base)
    est, counts, model, K = fine_localization(
        signals, base, net.kernel, discs_per_side=net.discs_per_side, radius=net.radius, C=net.C,
        delta=net.delta, gamma=net.gamma, intercept=net.intercept, unclaimed=net.unclaimed,
        area=(np.zeros(2), np.full(2, net.field_size)) if net.disc_area == "field" else None)
    metrics = {"num_base_sensors": n, "num_unknown": len(est), "discs": len(model.centres_),
               "disc_radius": model.radius_, "unclaimed": int((counts == 0).sum()),
               **_kernel_metrics(K), **_solver_metrics(getattr(model, "solver_", None))}
    estimates = {"estimated": est.tolist(), "base": base.tolist()}
    if truth is not None:
        metrics.update(error_stats(est, truth))
        claimed = counts > 0
        metrics["mean_error_claimed"] = (float(np.linalg.norm(est - truth, axis=1)[claimed].mean())
                                         if claimed.any() else None)
        metrics.update(edge_split(est, truth, net.field_size))
        estimates["true"] = truth.tolist()
    return {"metrics": metrics, "placement": None, "error_map": None, "history": {},
            "estimates": estimates, "timing": {"study_seconds": time.perf_counter() - started}}


EDGE_BAND = 1.0  # field units: Fig. 7's sensors "at the edge" (36 % of a 20 x 20 grid on a 10-wide field)


def edge_split(est: np.ndarray, truth: np.ndarray, size: float, band: float = EDGE_BAND) -> dict:
    """The mean error of the unknown sensors within ``band`` of the field's border and of the
    others (``edge_fraction``: the share at the edge): where the fine study's error lies."""
    errors = np.linalg.norm(est - truth, axis=1)
    edge = (np.minimum(truth, size - truth) <= band).any(1)
    return {"edge_fraction": float(edge.mean()),
            "mean_error_edge": float(errors[edge].mean()) if edge.any() else None,
            "mean_error_interior": float(errors[~edge].mean()) if (~edge).any() else None}


def _coarse(net, signals, base: np.ndarray, truth: np.ndarray | None, started: float) -> dict:
    """Sec. 5.1: which unknown sensors lie in the region. The region is centred on the
    simulated field, or for a measured signal matrix on the base sensors' bounding box.
    Errors against the truth where it is known (simulations); for measured data, which has
    no truth for the unknown sensors, what was predicted and the base sensors' training error."""
    n = len(base)
    centre = region_centre(net.field_size, None if truth is not None else base)
    labels = in_region(base, centre, net.region_radius)
    if labels.all() or not labels.any():
        raise BeaconLabError("network.region_radius", "the region holds all or none of the base sensors")
    K = kernel_blocks(signals, n, net.kernel, delta=net.delta, gamma=net.gamma)
    solver = None
    if net.intercept:
        svm = SVC(C=net.C, kernel="precomputed").fit(K.train, labels.astype(int))
        interrupt.check()
        test_f, train_f, support = svm.decision_function(K.test), svm.decision_function(K.train), len(svm.support_)
    else:
        result = solve_no_bias(K.train, np.where(labels, 1.0, -1.0), net.C)
        coef = result.coef[:, 0]
        test_f, train_f, support = K.test @ coef, K.train @ coef, int((result.alpha[:, 0] > 0).sum())
        solver = {"sweeps": result.sweeps, "max_violation": result.max_violation, "converged": result.converged}
    predicted, trained = test_f > 0, train_f > 0
    metrics = {"num_base_sensors": n, "num_unknown": len(predicted), "predicted_inside": int(predicted.sum()),
               "training_error": float((trained != labels).mean()), "support_vectors": int(support),
               "region_centre_x": float(centre[0]), "region_centre_y": float(centre[1]),
               **_kernel_metrics(K), **_solver_metrics(solver)}
    estimates = {"inside_predicted": predicted.tolist(), "base": base.tolist()}
    if truth is not None:
        inside = in_region(truth, centre, net.region_radius)
        wrong = int((predicted != inside).sum())
        metrics.update({"misclassified": wrong, "test_error": wrong / max(int(inside.sum()), 1),
                        "failure_rate": wrong / len(truth)})
        estimates["true"] = truth.tolist()
    return {"metrics": metrics, "placement": None, "error_map": None, "history": {},
            "estimates": estimates, "timing": {"study_seconds": time.perf_counter() - started}}
