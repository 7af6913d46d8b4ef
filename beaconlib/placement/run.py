"""The placement engine as a spec sees it: ``placement: {kind: optimized}`` resolved to
beacons, and what every placement is told about itself (the bound it predicts, chance, and
the bound with each beacon failed)."""

from __future__ import annotations

import numpy as np

from beaconlib.errors import BeaconLabError
from beaconlib.placement.information import (
    ChannelModel,
    chance_rmse,
    crossings_to,
    objective_lattice,
    score,
    site_signals,
)
from beaconlib.placement.optimize import Design, optimize
from beaconlib.sim.evaluation import failure_sets
from beaconlib.sim.layouts import Placement, fixed_placement
from beaconlib.sim.maps import FloorPlan, lattice_shape
from beaconlib.sim.propagation import RFModel
from beaconlib.specs import ExperimentSpec

__all__ = ["bound_report", "design_document", "optimized_design", "resolve_placement"]


def _lattice(spec: ExperimentSpec, plan: FloorPlan):
    return objective_lattice(plan, spec.evaluation.step, spec.evaluation.offset)


def optimized_design(spec: ExperimentSpec, plan: FloorPlan, *, count: int | None = None,
                     rf: RFModel | None = None) -> Design:
    """The engine's answer for the spec's ``placement`` (``count`` overrides its count)."""
    p = spec.placement
    if p.locked_run is not None and p.locked is None:
        raise BeaconLabError("placement.locked_run", "a run's placement is locked by the service at submit; "
                             "a local run takes the beacons themselves in placement.locked")
    locked = None
    if p.locked:
        locked = (np.array([[b.x, b.y] for b in p.locked], dtype=np.float64),
                  np.array([b.channel for b in p.locked], dtype=np.int64))
    lattice = _lattice(spec, plan)
    return optimize(plan, rf or RFModel.from_spec(spec), spec.channels, lattice.points.numpy().astype(np.float64),
                    lattice.counts.numpy(), count=count if count is not None else p.count,
                    target=None if count is not None else p.target, objective=p.objective, robust=p.robust,
                    lazy=p.lazy, swap_passes=p.swap_passes, seed=spec.seed, ambiguity=p.ambiguity, locked=locked)


def design_document(design: Design) -> dict:
    """The result document's ``design`` section."""
    return {
        "objective": design.objective,
        "value": design.value,
        "bound": design.bound,
        "robust_value": design.robust_value,
        "locked": design.locked,
        "gains": list(design.gains),
        "target_met": design.target_met,
        "seconds": design.seconds,
        "evaluations": design.evaluations,
        "trace": design.trace,
        "front": design.front,
    }


def resolve_placement(spec: ExperimentSpec, plan: FloorPlan, rf: RFModel | None = None
                      ) -> tuple[Placement, dict | None]:
    """The placement a localization spec with a fixed or optimized placement runs on, and
    the engine's ``design`` section (None for a fixed one)."""
    if spec.placement.kind == "optimized":
        design = optimized_design(spec, plan, rf=rf)
        return Placement(design.positions, design.channel, spec.channels), design_document(design)
    return fixed_placement(spec, plan), None


MAX_FAILURE_BEACONS = 64  # placements beyond this are not analysed beacon by beacon


def bound_report(spec: ExperimentSpec, plan: FloorPlan, placement: dict) -> tuple[dict, dict | None]:
    """What every localization result says of its placement: metrics ``crlb_bound`` (the
    spec's objective of this placement: what the RF model's information predicts, map
    units), ``chance_rmse`` (always answering the centre) and, for up to
    ``MAX_FAILURE_BEACONS`` beacons, ``failure_worst_bound`` / ``failure_mean_bound`` (the
    bound with any one beacon, or any set of ``evaluation.failure_k``, failed), with the bound
    per beacon (or set) for ``failures``."""
    lattice = _lattice(spec, plan)
    points = lattice.points.numpy().astype(np.float64)
    rf = RFModel.from_spec(spec)
    beacons = placement.get("beacons", [])
    positions = np.array([[b["x"], b["y"]] for b in beacons], dtype=np.float64).reshape(-1, 2)
    channel = np.array([b["channel"] for b in beacons], dtype=np.int64)
    objective = spec.placement.objective
    model = ChannelModel(points, rf, placement["channels"], plan.width, plan.height)
    sig = site_signals(points, positions, crossings_to(points, positions, plan).astype(np.float64), rf)
    for j, c in enumerate(channel):
        model.add(sig.s[:, j], sig.g[:, j], int(c))
    e = spec.evaluation
    nx, ny = lattice_shape(plan.width, plan.height, e.step, e.offset)
    gx, gy = np.meshgrid(e.offset + e.step * np.arange(nx), e.offset + e.step * np.arange(ny))
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    metrics = {"crlb_bound": float(score(model.information(), objective)), "chance_rmse": chance_rmse(plan, grid)}
    if not 0 < len(beacons) <= MAX_FAILURE_BEACONS:
        return metrics, None
    failed = []
    sets = failure_sets(len(beacons), e.failure_k, spec.seed)
    for chosen in sets:  # the sets the localizer's failure analysis fails too
        for j in chosen:
            model.add(sig.s[:, j], sig.g[:, j], int(channel[j]), sign=-1.0)
        failed.append(float(score(model.information(), objective)))
        for j in chosen:
            model.add(sig.s[:, j], sig.g[:, j], int(channel[j]))
    metrics.update(failure_worst_bound=max(failed), failure_mean_bound=float(np.mean(failed)))
    section = {"bound": failed}
    if e.failure_k > 1:
        section.update(k=e.failure_k, sets=[list(c) for c in sets])
    return metrics, section
