"""Run an experiment spec end to end: ``run_experiment(spec)`` returns the result document
of ``beaconlib.results`` (JSON-ready; ``validate_result`` accepts it), the same for every
method so that all of them compare.

Each method family has one runner behind the ``Runner`` protocol, registered in ``RUNNERS``
under the name ``runner_name(spec)`` gives (the subpackage it lives in); a runner returns
the method's part of the document (metrics, placement, error map, history, estimates, its
timings and, where it chose one, the ``environment`` device) and ``run_experiment`` adds
what every run has: kind, spec, total time, versions and seed."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import sklearn
import torch

from beaconlib.baselines.runner import run_baseline, run_baselines
from beaconlib.errors import BeaconLabError
from beaconlib.grouping import Callback, Member, group_key
from beaconlib.nbp.run import run_localization, run_localization_group
from beaconlib.network.run import run_network
from beaconlib.placement.run import bound_report, optimized_design
from beaconlib.results import result_document
from beaconlib.runnable import check_runnable
from beaconlib.selection.study import run_selection
from beaconlib.sim.layouts import Placement
from beaconlib.sim.maps import FloorPlan, load_map
from beaconlib.sim.propagation import RFModel
from beaconlib.specs import ExperimentSpec
from beaconlib.survey.dataset import Survey
from beaconlib.survey.run import run_survey
from beaconlib.survey.simulate import fitted_spec
from beaconlib.version import __version__

__all__ = ["RUNNERS", "Callback", "Runner", "environment", "run_experiment", "run_group", "runner_name"]



class Runner(Protocol):
    """Runs one kind of spec. ``plan``: the floor plan (None for kinds without one);
    ``callback(kind, iteration, payload)``: progress, snapshots and checkpoints (True
    stops the run with ``Cancelled``); ``resume``: a training state from a checkpoint;
    ``device``: overrides ``training.device``. Kinds that neither train nor use a device
    accept and ignore the last two."""

    def __call__(self, spec: ExperimentSpec, plan: FloorPlan | None, *, callback: Callback | None = None,
                 resume: dict | None = None, device: str | None = None) -> dict: ...


RUNNERS: dict[str, Runner] = {
    "nbp": run_localization,  # seed 000: a learned localizer (learned or fixed placement)
    "baselines": run_baselines,  # kNN, kernel SVM or ranging on a fixed placement
    "selection": run_selection,  # seed 002
    "network": run_network,  # seed 003
    "survey": run_survey,  # real surveys (#14); also takes ``survey=`` (a pre-loaded dataset)
}


def runner_name(spec: ExperimentSpec) -> str:
    """The ``RUNNERS`` entry that runs ``spec``."""
    if spec.kind == "localization":
        return "nbp" if spec.inference.kind == "learned" else "baselines"
    return {"beacon-selection": "selection", "network-localization": "network", "survey": "survey"}[spec.kind]


def environment(seed: int, device: str = "cpu", group_size: int | None = None) -> dict:
    """Versions, device and seed; ``group_size`` for a run trained in a group of that many."""
    env = {
        "versions": {
            "beaconlib": __version__,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "scikit-learn": sklearn.__version__,
        },
        "device": device,
        "seed": seed,
    }
    if group_size is not None:
        env["group_size"] = group_size
    return env


def run_experiment(
    spec: ExperimentSpec,
    *,
    plan: FloorPlan | None = None,
    callback: Callback | None = None,
    resume: dict | None = None,
    device: str | None = None,
    survey: Survey | None = None,
) -> dict:
    """Run ``spec``; ``plan`` overrides ``spec.map`` (e.g. a map fetched from the service),
    ``resume`` is a training state from a checkpoint callback, ``survey`` the dataset of a
    survey spec, or of a localization spec's ``propagation.fit``, when it is already loaded
    (the worker's download of a stored dataset)."""
    started = time.perf_counter()
    if plan is None and spec.needs_map:
        plan = load_map(spec.map)
    check_runnable(spec, plan)  # the service's check at submit: refused here too, before any work
    name = runner_name(spec)
    if survey is not None and name != "survey" and spec.propagation.fit is None:
        raise BeaconLabError("survey", f"a survey dataset was given to a {spec.kind} spec without propagation.fit")
    fit = None
    if spec.kind == "localization":  # propagation.fit: the survey's fitted constants, written into the spec
        spec, fit = fitted_spec(spec, plan, survey)
    extra = {"survey": survey} if name == "survey" else {}
    result = RUNNERS[name](spec, plan, callback=callback, resume=resume, device=device, **extra)
    if fit is not None:
        result["metrics"].update({"propagation_fit_rms_db": fit.rms_db, "propagation_fit_sigma_db": fit.sigma_db,
                                  "propagation_fit_readings": fit.readings})
    if spec.kind == "localization":
        _placement_report(spec, plan, result)
    return _document(spec, result, started)


def _placement_report(spec: ExperimentSpec, plan: FloorPlan, result: dict) -> None:
    """What every localization result says of its placement (``placement.run.bound_report``:
    the bound it predicts, chance, the bound with each beacon failed) and, for an optimized
    placement with ``placement.front``, an optimized layout at each of those counts scored
    by the kNN localizer."""
    if result.get("placement"):
        metrics, failures = bound_report(spec, plan, result["placement"])
        result["metrics"].update(metrics)
        if failures:
            result["failures"] = {**result.get("failures", {}), **failures}
    if spec.placement.kind == "optimized" and spec.placement.front and result.get("design"):
        result["design"]["scored"] = score_front(spec, plan)


def score_front(spec: ExperimentSpec, plan: FloorPlan) -> dict:
    """The count-against-accuracy front: an optimized layout at each ``placement.front``
    count, its objective and the kNN localizer's RMSE and P75 on it (the spec's kNN
    settings and evaluation protocol)."""
    rf = RFModel.from_spec(spec)
    knn = spec.model_copy(update={"inference": spec.inference.model_copy(update={"kind": "knn"})})
    out: dict[str, list] = {"beacons": [], "objective": [], "rmse": [], "p75_error": []}
    for count in sorted(set(spec.placement.front)):
        design = optimized_design(spec, plan, count=count, rf=rf)
        placement = Placement(design.positions, design.channel, spec.channels)
        scored = run_baseline(knn, plan, placement, rf, analyse_failures=False)["metrics"]
        out["beacons"].append(len(placement))
        out["objective"].append(design.bound)
        out["rmse"].append(scored["rmse"])
        out["p75_error"].append(scored["p75_error"])
    return out


def run_group(
    members: list[Member | ExperimentSpec],
    *,
    plan: FloorPlan | None = None,
    on_leave: Callable[[int, object], None] | None = None,
    device: str | None = None,
) -> list[dict | Exception]:
    """Members (``beaconlib.Member``: a spec, its callback, the state it resumes from and
    its stop; a bare spec is a member with none) whose specs share a ``group_key``, trained
    as one model (``beaconlib.nbp.group``): per member, the result document
    ``run_experiment`` gives it alone (with ``environment.group_size``; its timings are its
    share), the ``Cancelled`` (with the training state) that stopped it, or the exception
    that ended it (``beaconlib.Outcome.of`` says which): a member's failure is its own, the
    others go on. ``on_leave(i, outcome)``: told of a member that leaves the group early, as
    it leaves."""
    started = time.perf_counter()
    members = [m if isinstance(m, Member) else Member(m) for m in members]
    specs = [m.spec for m in members]
    keys = {group_key(spec) for spec in specs}
    if not specs or None in keys or len(keys) != 1:
        raise ValueError("run_group needs specs that share one group key (beaconlib.group_key)")
    if plan is None:
        plan = load_map(specs[0].map)
    out: list[dict | Exception | None] = [None] * len(specs)
    runnable = []
    for i, spec in enumerate(specs):
        try:
            check_runnable(spec, plan)
            runnable.append(i)
        except BeaconLabError as exc:
            out[i] = exc

    left = None if on_leave is None else (lambda k, outcome: on_leave(runnable[k], outcome))
    parts = run_localization_group([members[i] for i in runnable], plan, on_leave=left, device=device)
    for i, part in zip(runnable, parts, strict=True):
        if not isinstance(part, Exception):
            _placement_report(specs[i], plan, part)
        out[i] = part if isinstance(part, Exception) else _document(specs[i], part, started)
    return out


def _document(spec: ExperimentSpec, result: dict, started: float) -> dict:
    """A runner's part completed with what every run has: kind, spec, total time, versions."""
    chosen = result.pop("environment", {})
    result.setdefault("history", {})
    result["timing"] = {**result.get("timing", {}), "total_seconds": time.perf_counter() - started}
    result["kind"] = spec.kind
    result["spec"] = spec.model_dump(mode="json")
    result["environment"] = environment(spec.seed, **chosen)
    return result_document(result)
