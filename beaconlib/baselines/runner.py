"""Run an inference baseline on a fixed placement and evaluate it with the common protocol."""

from __future__ import annotations

import time

import numpy as np
import torch

from beaconlib.baselines.fingerprints import grid_fingerprints, random_fingerprints
from beaconlib.baselines.knn import KnnLocalizer, select_k
from beaconlib.baselines.ranging import RangingLocalizer, check_one_beacon_per_channel
from beaconlib.baselines.sizes import VALIDATION_STEP_FACTOR, check_database_sizes
from beaconlib.network.discs import DiscLocalizer
from beaconlib.placement.run import resolve_placement
from beaconlib.sim.evaluation import EvalConfig, eval_generator, evaluate, failure_part
from beaconlib.sim.layouts import Placement
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel

__all__ = ["log_powers", "run_baseline", "run_baselines"]


def _numpy_predictor(fn, transform=None):
    def predict(powers: torch.Tensor) -> torch.Tensor:
        x = powers.cpu().numpy().astype(np.float64)
        if transform is not None:
            x = transform(x)
        return torch.as_tensor(fn(x), dtype=torch.float64)

    return predict


def log_powers(x: np.ndarray) -> np.ndarray:
    return np.log(x + 1e-6)


def run_baseline(spec, plan: FloorPlan, placement: Placement, rf: RFModel, *, callback=None,
                 analyse_failures: bool = True) -> dict:
    inf = spec.inference
    gen = torch.Generator().manual_seed(spec.seed)
    history: dict[str, list] = {}
    extras: dict[str, float] = {}
    started = time.perf_counter()
    if inf.kind == "knn":
        check_database_sizes(plan, inf.knn)
        train = grid_fingerprints(plan, rf, placement, inf.knn.fingerprint_step, inf.knn.fingerprint_draws, gen)
        validation = grid_fingerprints(plan, rf, placement, inf.knn.fingerprint_step * VALIDATION_STEP_FACTOR,
                                       inf.knn.validation_draws, gen)
        best_k, table = select_k(inf.knn.ks, train, validation)
        history = {"k": list(table), "validation_rmse": list(table.values())}
        if callback:
            for k, rmse in table.items():
                callback("metrics", k, {"knn_validation_rmse": rmse})
        model = KnnLocalizer(best_k).fit(*train)
        predict = _numpy_predictor(model.predict)
        extras = {"best_k": best_k, **{f"validation_rmse_k{k}": v for k, v in table.items()}}
    elif inf.kind == "kernel-svm":
        features, positions = random_fingerprints(plan, rf, placement, inf.svm.samples, gen)
        model = DiscLocalizer(
            discs_per_side=inf.svm.discs_per_side, radius=inf.svm.radius, C=inf.svm.C,
            kernel="rbf", gamma=inf.svm.gamma,
        ).fit(log_powers(features), positions)
        predict = _numpy_predictor(model.predict, log_powers)
        extras = {"discs": len(model.centres_), "disc_radius": model.radius_}
    elif inf.kind == "ranging":
        check_one_beacon_per_channel(placement)
        features, positions = random_fingerprints(plan, rf, placement, inf.ranging.samples, gen)
        bounds = (np.zeros(2), np.array([plan.width, plan.height]))
        model = RangingLocalizer(placement, bounds=bounds).fit(features, positions)
        predict = _numpy_predictor(model.predict)
        extras = {f"path_loss_slope_ch{c}": float(s) for c, s in enumerate(model.coef_[:, 1])}
    else:  # pragma: no cover
        raise ValueError(inf.kind)
    fit_seconds = time.perf_counter() - started
    started = time.perf_counter()
    evaluated = evaluate(plan, rf, placement.positions, placement.assignment(), predict,
                         EvalConfig.from_spec(spec), eval_generator(spec.seed))
    failures, failure_metrics = failure_part(spec, plan, rf, placement, predict) if analyse_failures else (None, {})
    return {
        **({"failures": failures} if failures else {}),
        "metrics": {**evaluated.metrics, **extras, **failure_metrics},
        "placement": placement.to_dict(),
        "error_map": evaluated.error_map_dict(),
        "history": history,
        "timing": {"fit_seconds": fit_seconds, "eval_seconds": time.perf_counter() - started},
    }


def run_baselines(spec, plan: FloorPlan, *, callback=None, resume=None, device=None) -> dict:
    """A ``localization`` spec with a baseline localizer (kNN, kernel SVM, ranging) on its
    fixed placement, run on the CPU (nothing here trains by gradient: ``resume`` and
    ``device`` do not apply)."""
    rf = RFModel.from_spec(spec)
    placement, design = resolve_placement(spec, plan, rf)
    result = run_baseline(spec, plan, placement, rf, callback=callback)
    if design is not None:
        result["design"] = design
        result["timing"]["optimize_seconds"] = design["seconds"]
    return {**result, "environment": {"device": "cpu"}}
