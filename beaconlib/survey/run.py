"""Kind ``survey``: read (or take) a survey, split it, fit the path-loss model to the
training part, run the spec's localization methods on the test points and score them.

``run_survey(spec, plan, survey=None, ...)`` returns the runner's part of the result
document (``beaconlib.results``): flat ``metrics`` (``<method>_mean_error``,
``_median_error``, ``_p75_error``, ``_p95_error``, ``_rmse`` in metres, the fit's
``fit_rms_db``, ``fit_sigma_db`` and shared parameters), an ``error_map`` (the best
method's mean error per cell of the test points), the ``survey`` section (dataset summary,
transmitters, the fit with its intervals and residual map, each method's summary, the test
points with every method's error at each, with ``survey.keep`` the keep-k curves of
``beaconlib.survey.keep``) and, with sim-to-real, the training history.

A dataset given as a path is read here (``load_dataset``); a stored dataset's id needs the
survey passed in (the worker downloads it from the service).

The best method is chosen on validation, never on the test points (``validated_pick``): each
method is trained on the training part less one validation fold (the folds of
``survey.validation``, matched to the split) and scored on that fold by its P75; the pick's
test errors are the headline (``best_method_*``), and every method's test errors stay in
``survey.methods``, labelled as test errors. ``survey.baselines`` scores chance (answering
the training part's centre) and the ten-line reference kNN (``reference_knn``) on the same
test points; ``best_method_p75_vs_reference`` is the pick's P75 over the reference's."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.nbp.training import resolve_device
from beaconlib.sim.maps import FloorPlan
from beaconlib.specs import ExperimentSpec
from beaconlib.survey.csv_format import read_survey
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import PathLossFit, fit_path_loss, map_extent, residual_map, survey_box
from beaconlib.survey.gp import gp_fingerprint
from beaconlib.survey.keep import keep_study
from beaconlib.survey.methods import (
    floor_classifier,
    kernel_svm,
    knn,
    mlp,
    ranging,
    reference_knn,
    resolve_validation,
    validation_folds,
)
from beaconlib.survey.metrics import point_errors, summary
from beaconlib.survey.sim_to_real import sim_to_real
from beaconlib.survey.tetam import read_tetam

__all__ = ["check_on_plan", "load_dataset", "run_survey", "split_survey", "thin"]


def load_dataset(path: str | Path, format: str = "auto", window: float | None = None) -> Survey:
    """A local dataset: a folder with ``points.csv`` and ``transmitters.csv`` (``csv``) or a
    tetam root (``tetam``: it has ``cnf/tetam.dev``); ``auto`` tells them apart."""
    root = Path(path)
    if not root.is_dir():
        raise BeaconLabError("survey.dataset", f"{str(path)[:300]!r} is not a folder")
    is_tetam = (root / "cnf" / "tetam.dev").is_file()
    if format == "auto":
        format = "tetam" if is_tetam else "csv"
    if format == "tetam":
        if not is_tetam:
            raise BeaconLabError("survey.dataset", f"{root}: no cnf/tetam.dev, not a tetam layout")
        return read_tetam(root, window=window or 1.0, period=window or 1.0)
    if window is not None:
        raise BeaconLabError("survey.window", "window applies to the tetam layout only")
    points, transmitters = root / "points.csv", root / "transmitters.csv"
    for file in (points, transmitters):
        if not file.is_file():
            raise BeaconLabError("survey.dataset", f"{root}: no {file.name} (a CSV dataset is points.csv + "
                                 "transmitters.csv)")
    return read_survey(points, transmitters)


def thin(survey: Survey, limit: int | None) -> Survey:
    """At most ``limit`` samples per (group, position), evenly spread over each one's samples."""
    if limit is None:
        return survey
    keys = np.array([f"{g}\x00{x:.6f}\x00{y:.6f}" for g, (x, y) in zip(survey.group, survey.xy, strict=True)])
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    order = np.argsort(inverse, kind="stable")
    rank = np.empty(len(keys), dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank[order] = np.arange(len(keys)) - np.repeat(starts, counts)
    total = counts[inverse]
    step = np.maximum(total / limit, 1.0)
    keep = (total <= limit) | (np.floor(rank / step) != np.floor((rank - 1) / step))
    return survey.subset(keep)


def split_survey(spec: ExperimentSpec, survey: Survey) -> tuple[Survey, Survey]:
    """(train, test): by group, or a random ``test_fraction`` of the distinct (group,
    position)s held out whole (at least one, and one kept; seed: the split's, else the
    spec's)."""
    split = spec.survey.split
    if split.by == "group":
        try:
            train, test = survey.split(split.train, split.test)
        except BeaconLabError as exc:
            raise BeaconLabError("survey.split", exc.message) from None
    else:
        keys = np.array([f"{g}\x00{x:.6f}\x00{y:.6f}" for g, (x, y) in zip(survey.group, survey.xy, strict=True)])
        unique, inverse = np.unique(keys, return_inverse=True)
        if len(unique) < 2:
            raise BeaconLabError("survey.split", f"a random split needs two or more (group, position)s; the survey has "
                                 f"{len(unique)}")
        rng = np.random.default_rng(spec.seed if split.seed is None else split.seed)
        count = min(max(round(split.test_fraction * len(unique)), 1), len(unique) - 1)  # one out, one kept at least
        held = rng.permutation(len(unique))[:count]
        test_mask = np.isin(inverse.reshape(-1), held)
        train, test = survey.subset(~test_mask), survey.subset(test_mask)
    if len(train) < 2 or len(test) < 1:
        raise BeaconLabError("survey.split", f"{len(train)} training and {len(test)} test samples: too few")
    return train, test


def check_on_plan(survey: Survey, plan: FloorPlan | None) -> None:
    """The survey's transmitters lie on ``plan`` (the survey and the map share one frame)."""
    if plan is None:
        return
    txy = survey.transmitter_xy
    outside = (txy < 0).any(1) | (txy[:, 0] > plan.width) | (txy[:, 1] > plan.height)
    if outside.any():
        bad = int(np.argmax(outside))
        raise BeaconLabError(
            "map",
            f"transmitter {survey.transmitters[bad]!r} at {txy[bad].tolist()} lies outside "
            f"the floor plan ({plan.width:g} x {plan.height:g}): the survey and the map need one frame",
        )


def _fit_metrics(fit: PathLossFit) -> dict:
    out = {"fit_rms_db": fit.rms_db, "fit_sigma_db": fit.sigma_db, "fit_readings": fit.readings}
    for name, transmitter, value, lo, hi in fit.parameters:
        if transmitter is None and value is not None:
            out.update({f"fit_{name}": value, f"fit_{name}_ci_low": lo, f"fit_{name}_ci_high": hi})
    return out


def _method(
    name: str,
    spec: ExperimentSpec,
    fit: PathLossFit,
    train: Survey,
    test: Survey,
    plan: FloorPlan | None,
    floor: np.ndarray | None = None,
    validation: dict | None = None,
    **training,
) -> tuple[np.ndarray, dict, dict]:
    """(estimates, extra metrics, history) of one method on ``test``'s readings: it is given
    them without their positions (``Survey.unplaced``), so no method can read them;
    ``floor``: each test point's estimated floor (``estimate_floors``); ``validation``: the
    resolved scheme its hyper-parameters are chosen by (``resolve_validation``)."""
    s, seed, test = spec.survey, spec.seed, test.unplaced()
    if name in ("knn", "weighted-knn"):
        return (*knn(train, test, weighted=name == "weighted-knn", ks=s.knn.ks, seed=seed,
                     missing_dbm=s.missing_dbm, validation=validation), {})
    if name == "kernel-svm":
        return (*kernel_svm(train, test, discs_per_side=s.svm.discs_per_side, radius=s.svm.radius, C=s.svm.C,
                            gamma=s.svm.gamma, samples=s.svm.samples, seed=seed, missing_dbm=s.missing_dbm), {})
    if name == "mlp":
        return (*mlp(train, test, hidden=tuple(s.mlp.hidden), iterations=s.mlp.iterations, seed=seed,
                     missing_dbm=s.missing_dbm), {})
    if name == "ranging":
        return (*ranging(fit, test, plan, survey_box(train, plan), receiver_height(train, floor), floor), {})
    if name == "gp-fingerprint":
        return (*gp_fingerprint(train, test, seed=seed, missing_dbm=s.missing_dbm, floor=floor), {})
    if name == "sim-to-real":  # one RF model: a per-transmitter fit is refitted shared for the simulator
        shared = fit if fit.shared else fit_path_loss(train, plan, shared=True, loss=s.fit.loss,
                                                      f_scale=s.fit.f_scale, d0=s.fit.d0)
        return sim_to_real(spec, shared, train, test, plan, floor=floor, **training)
    raise ValueError(name)  # pragma: no cover (the spec's Literal)


def estimate_all(spec: ExperimentSpec, fit: PathLossFit, train: Survey, test: Survey, plan: FloorPlan | None,
                 floor: np.ndarray | None, validation: dict, timing: dict | None = None,
                 **training) -> dict[str, tuple[np.ndarray, dict, dict]]:
    """``_method`` for each of the spec's methods, in its order (each one's seconds into
    ``timing``); ``ensemble`` the mean of the other methods' estimates (nothing of its own)."""
    out = {}
    for name in spec.survey.methods:
        if name != "ensemble":
            started = time.perf_counter()
            out[name] = _method(name, spec, fit, train, test, plan, floor, validation, **training)
            if timing is not None:
                timing[f"{name.replace('-', '_')}_seconds"] = time.perf_counter() - started
    if "ensemble" in spec.survey.methods:
        out["ensemble"] = (np.mean([est for est, _, _ in out.values()], axis=0), {"ensemble_of": len(out)}, {})
    return {name: out[name] for name in spec.survey.methods}


def receiver_height(train: Survey, floor: np.ndarray | None):
    """The height ranging takes a test point to be at: the median of the training points'
    on its (estimated) ``floor``, else of them all; None without heights."""
    if train.z is None:
        return None
    if floor is None or train.floor is None:
        return float(np.median(train.z))
    by_floor = {f: float(np.median(train.z[train.floor == f])) for f in np.unique(train.floor)}
    return np.array([by_floor.get(f, float(np.median(train.z))) for f in floor])


def estimate_floors(spec: ExperimentSpec, train: Survey, test: Survey,
                    validation: dict) -> tuple[np.ndarray | None, dict | None]:
    """(each test point's floor by the fingerprint floor classifier, its validation curve);
    (None, None) when the training points have no floors."""
    if train.floor is None:
        return None, None
    s = spec.survey
    return floor_classifier(train, test.unplaced(), ks=s.knn.ks, seed=spec.seed, missing_dbm=s.missing_dbm,
                            validation=validation)


PICK_BY = "p75"  # the validated pick's score: the third quartile (EvAAL's), in metres


def _validation_of(spec: ExperimentSpec, train: Survey) -> dict:
    """The resolved validation scheme for ``train`` (``resolve_validation``)."""
    return resolve_validation(spec.survey.validation.model_dump(), spec.survey.split.by, train)


def validated_pick(spec: ExperimentSpec, train: Survey, plan: FloorPlan | None, validation: dict, *,
                   device: str | None = None) -> tuple[str, dict | None, str | None]:
    """(the method chosen, its validation record, why it was not validated): each of the
    spec's methods fitted to the training part less its first validation fold (the folds of
    ``validation``, as k is chosen) and scored there by ``PICK_BY``; ties go to the method
    listed first. Only the training part is read: the test points cannot move the pick. One
    method: it, unscored. A training part too small to validate on (a fold that leaves too
    few samples for a method's own checks) gives the first listed method, unscored, and says
    why: never a figure chosen on the test. A stop during the pick carries no training state
    (the run's checkpoint stays the run's own model's, not the pick's)."""
    s = spec.survey
    if len(s.methods) == 1:
        return s.methods[0], None, None
    try:
        fold, how = validation_folds(train.xy, spec.seed, labels=train.group, **validation)
        held = fold == 0
        inner, outer = train.subset(~held), train.subset(held)
        fit = fit_path_loss(inner, plan, shared=s.fit.shared, loss=s.fit.loss, f_scale=s.fit.f_scale, d0=s.fit.d0)
        inner_validation = _validation_of(spec, inner)
        floor, _ = estimate_floors(spec, inner, outer, inner_validation)
        scores = {name: summary(point_errors(estimates, outer.xy), floor, outer.floor)
                  for name, (estimates, _, _) in estimate_all(spec, fit, inner, outer, plan, floor, inner_validation,
                                                              device=device).items()}
    except Cancelled:
        raise Cancelled() from None
    except BeaconLabError as exc:
        return s.methods[0], None, (f"the best method is the first listed, {s.methods[0]}, not validated: "
                                    f"the training part is too small to hold a fold out ({exc})")
    pick = min(s.methods, key=lambda m: scores[m][PICK_BY])
    record = {"parameter": "method", "values": list(s.methods), "score": f"{PICK_BY}_m",
              "scores": [scores[m][PICK_BY] for m in s.methods], "chosen": pick, "held_out_samples": int(held.sum()),
              "trained_samples": int((~held).sum()), "summaries": scores, **how}
    return pick, record, None


def run_survey(spec: ExperimentSpec, plan: FloorPlan | None, *, survey: Survey | None = None, callback=None,
               resume: dict | None = None, device: str | None = None) -> dict:
    """A ``survey`` spec on ``plan`` (None: no walls); ``survey`` a pre-loaded dataset,
    else ``spec.survey.dataset`` is read as a local path."""
    s = spec.survey
    if not spec.needs_map:  # no floor plan (the service passes a frame over the survey's extent): no walls
        plan = None
    if survey is None:
        if isinstance(s.dataset, int):
            raise BeaconLabError("survey.dataset", "a dataset id needs the service: the worker passes the survey it "
                                 "downloads; for a local run give the dataset's path")
        survey = load_dataset(s.dataset, s.format, s.window)
    started = time.perf_counter()
    check_on_plan(survey, plan)
    train, test = split_survey(spec, thin(survey, s.max_per_point))
    fit = fit_path_loss(train, plan, shared=s.fit.shared, loss=s.fit.loss, f_scale=s.fit.f_scale, d0=s.fit.d0)
    timing = {"fit_seconds": time.perf_counter() - started}
    metrics: dict = {"train_points": len(train), "test_points": len(test), **_fit_metrics(fit)}
    methods, errors, history, environment, warnings, validation = {}, {}, {}, {}, [], {}
    scheme = _validation_of(spec, train)
    floor, curve = estimate_floors(spec, train, test, scheme)
    if curve is not None:
        validation["floor"] = curve
        if test.floor is not None:
            metrics["floor_hit_rate"] = float((floor == test.floor).mean())
    estimated = estimate_all(spec, fit, train, test, plan, floor, scheme, timing, callback=callback, resume=resume,
                             device=device)
    for name, (estimates, extras, trained) in estimated.items():
        prefix = name.replace("-", "_")
        if "validation" in extras:
            validation[name] = extras.pop("validation")
        errors[name] = point_errors(estimates, test.xy)
        methods[name] = summary(errors[name], floor, test.floor)
        for stat, value in methods[name].items():
            if stat != "floor_hit_rate":  # the floor classifier's, one for every method
                metrics[f"{prefix}_rmse" if stat == "rmse" else f"{prefix}_{stat}_error"] = value
        metrics.update({k if k.startswith(prefix) else f"{prefix}_{k}": v for k, v in extras.items()})
        if trained:
            history, environment = trained, {"device": str(resolve_device(device or spec.training.device))}
    keep = None
    if s.keep is not None:
        started = time.perf_counter()
        keep = keep_study(spec, fit, train, test, plan, bounds=survey_box(train, plan), device=device)
        timing["keep_seconds"] = time.perf_counter() - started
    started = time.perf_counter()
    best, picked, unvalidated = validated_pick(spec, train, plan, scheme, device=device)
    if picked is not None:
        timing["pick_seconds"] = time.perf_counter() - started
    if unvalidated is not None:
        warnings.append(unvalidated)
    for stat in ("mean", "p75", "p95"):  # the pick's test errors: the headline
        metrics[f"best_method_{stat}_error"] = methods[best][stat]
    # what every figure stands beside: chance (always answering the training part's centre)
    # and the ten-line reference kNN
    baselines = {"chance": summary(point_errors(np.repeat(train.xy.mean(0)[None], len(test), 0), test.xy)),
                 "reference-knn": summary(point_errors(reference_knn(train, test.unplaced()), test.xy))}
    for name, stats in baselines.items():
        for stat in ("mean", "p75"):
            metrics[f"{name.replace('-', '_')}_{stat}_error"] = stats[stat]
    if baselines["reference-knn"]["p75"] > 0:
        metrics["best_method_p75_vs_reference"] = methods[best]["p75"] / baselines["reference-knn"]["p75"]
    if "penalised_p75" in methods[best]:
        metrics["best_method_penalised_p75_error"] = methods[best]["penalised_p75"]
    fit_doc = fit.to_dict()
    result = {
        "metrics": metrics,
        "error_map": {**residual_map(test.xy, errors[best], map_extent(train, plan)), "metric": "mean_error"},
        "history": history,
        "survey": {
            "dataset": {"source": str(s.dataset)[:100], "transmitters": len(survey.transmitters), "points": len(survey),
                        "train_points": len(train), "test_points": len(test), "groups": len(survey.groups),
                        "heard_fraction": survey.summary()["heard_fraction"], "dropped_readings": survey.dropped,
                        "best_method": best,
                        "best_method_chosen_on": "validation" if picked is not None else "first listed",
                        "validation_by": scheme["by"]},
            "transmitters": [{"id": t, "x": float(x), "y": float(y)}
                             for t, (x, y) in zip(survey.transmitters, survey.transmitter_xy, strict=True)],
            "fit": fit_doc,
            "methods": methods,
            "baselines": baselines,
            # to 0.1 mm: a test set of tens of thousands of windows stays a few MB
            "test_points": {"xy": np.round(test.xy, 4).tolist(), "group": [str(g)[:100] for g in test.group],
                            "errors": {m: np.round(e, 4).tolist() for m, e in errors.items()}},
        },
        "timing": timing,
    }
    if keep is not None:
        result["survey"]["keep"] = keep
    result["survey"]["warnings"] = [*fit.warnings, *warnings]
    result["survey"]["validation"] = validation
    if picked is not None:
        result["survey"]["pick"] = picked
    if environment:
        result["environment"] = environment
    return result
