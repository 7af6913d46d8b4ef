"""Errors of position estimates on real test points, and their summary as the indoor
positioning competitions report it: mean, median, RMSE, the 75th percentile (the EvAAL
competition's score), the 95th percentile (ISO/IEC 18305's CE95), and, where the points
have floors, the floor hit rate (the share of points placed on their own floor) and the
horizontal mean error of the points whose floor was right and of those whose floor was
wrong; with floors also the 75th percentile of the error with a penalty of
``FLOOR_PENALTY_M`` (15 m) per floor missed, as the IPIN competition (the EvAAL framework)
scores a multi-floor track."""

from __future__ import annotations

import numpy as np

from beaconlib.errors import BeaconLabError

STATISTICS = ("mean", "median", "rmse", "p75", "p95")
FLOOR_PENALTY_M = 15.0  # metres added per floor missed (IPIN competition tracks, EvAAL framework)


def point_errors(estimated: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N,) Euclidean distance between each estimate and its true position (N, 2)."""
    estimated, truth = np.asarray(estimated, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if estimated.shape != truth.shape or estimated.ndim != 2 or estimated.shape[1] != 2:
        raise BeaconLabError("estimates", f"shape {estimated.shape} where the truth is {truth.shape}")
    if not np.isfinite(estimated).all():
        raise BeaconLabError("estimates", f"{int((~np.isfinite(estimated)).any(1).sum())} estimates are not finite")
    return np.linalg.norm(estimated - truth, axis=1)


def summary(errors: np.ndarray, floor_estimated: np.ndarray | None = None,
            floor_truth: np.ndarray | None = None) -> dict[str, float]:
    """{mean, median, rmse, p75, p95} of ``errors`` (and ``floor_hit_rate``,
    ``mean_floor_right``, ``mean_floor_wrong`` (None: no such point) and ``penalised_p75``
    with floors);
    percentiles by linear interpolation (numpy's default)."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.size == 0:
        raise BeaconLabError("survey.split", "no test points to score")
    out = {
        "mean": float(errors.mean()),
        "median": float(np.median(errors)),
        "rmse": float(np.sqrt((errors**2).mean())),
        "p75": float(np.percentile(errors, 75)),
        "p95": float(np.percentile(errors, 95)),
    }
    if floor_estimated is not None and floor_truth is not None:
        right = np.asarray(floor_estimated) == np.asarray(floor_truth)
        out["floor_hit_rate"] = float(right.mean())
        out["mean_floor_right"] = float(errors[right].mean()) if right.any() else None
        out["mean_floor_wrong"] = float(errors[~right].mean()) if (~right).any() else None
        missed = np.abs(np.asarray(floor_estimated, dtype=np.float64) - np.asarray(floor_truth, dtype=np.float64))
        out["penalised_p75"] = float(np.percentile(errors + FLOOR_PENALTY_M * missed, 75))
    return out
