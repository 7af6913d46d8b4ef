"""Sim-to-real: seed 000's learned localizer trained on the simulator fitted to the survey
and asked for the real test points' positions.

The simulator is ``beaconlib.survey.fit.rf_model`` of a shared fit over the TRAINING
part's box (``beaconlib.survey.fit.survey_box``: its points and the transmitters, 1 m wider;
with a plan, widened to its walls and clipped to it; the test positions are read only to
score), with the fixed placement of the
survey's transmitters, each on its own channel (so ``channels`` = transmitters). Training is
``beaconlib.nbp.Trainer`` with the spec's ``training`` and ``inference`` sections, on the
map scaled to a longer side of 1 (the scale the presets are tuned for); the RF model is
rescaled with it (p0 s^-n for distances in units of s, dmin d0 / s), which changes no power.
Real readings enter as model power, 10^((dBm - ref_dbm) / 10), not heard = 0."""

from __future__ import annotations

import numpy as np
import torch

from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.nbp.localizer import Localizer
from beaconlib.nbp.training import TrainConfig, Trainer, resolve_device
from beaconlib.sim.layouts import Placement
from beaconlib.sim.maps import FloorPlan, grid_sites
from beaconlib.sim.propagation import RFModel
from beaconlib.specs import ExperimentSpec
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import (
    PathLossFit,
    model_power,
    reference_dbm,
    rf_model,
    same_floor_dbm,
    survey_box,
)


def frame(train: Survey, plan: FloorPlan | None) -> tuple[FloorPlan, np.ndarray, float]:
    """(``survey_box(train, plan)`` as a plan scaled to a longer side of 1, the origin, the
    scale s): unit coordinates = (metres - origin) / s. ``train``: the training part."""
    origin, hi = survey_box(train, plan)
    width, height = (hi - origin).tolist()
    s = float(max(width, height))
    walls = np.zeros((0, 4)) if plan is None else plan.walls
    scaled = np.clip((walls.reshape(-1, 2) - origin) / s, 0.0, [width / s, height / s]).reshape(-1, 4)
    unit = FloorPlan(name="survey-unit", width=width / s, height=height / s, walls=scaled,
                     sites=grid_sites(width / s, height / s, 5, 5), site_grid=(5, 5))
    return unit, origin, s


def scaled_model(rf: RFModel, s: float) -> RFModel:
    """The same powers with distances in units of ``s`` metres."""
    return RFModel("standard", p0=rf.p0 * s ** (-rf.zeta), zeta=rf.zeta, beta=rf.beta, noise_std=rf.noise_std,
                   saturation=rf.saturation, dmin=rf.dmin / s)


def sim_to_real(spec: ExperimentSpec, fit: PathLossFit, train: Survey, test: Survey, plan: FloorPlan | None, *,
                floor: np.ndarray | None = None, callback=None, resume: dict | None = None,
                device: str | None = None) -> tuple[np.ndarray, dict, dict]:
    """(estimates (N, 2) in metres, metrics, training history): trained over ``train``'s
    box, asked for ``test``'s readings (its positions are not read), those from other
    floors than ``floor`` (each test point's, estimated) raised by the fit's floor term
    (``same_floor_dbm``). ``fit`` must be shared
    (``rf_model``); a callback that returns True stops with ``Cancelled(state)``, and
    ``resume`` is such a state."""
    if len(fit.transmitters) > 64:
        raise BeaconLabError("survey.methods", "sim-to-real puts each transmitter on its own channel: at most 64")
    rf = rf_model(fit)
    unit, origin, s = frame(train, plan)
    positions = (fit.transmitter_xy - origin) / s
    if (positions < 0).any() or (positions[:, 0] > unit.width).any() or (positions[:, 1] > unit.height).any():
        raise BeaconLabError("map", "the survey's transmitters lie outside the floor plan")
    count = len(fit.transmitters)
    placement = Placement(positions, np.arange(count), count)
    dev = resolve_device(device or spec.training.device)
    torch.manual_seed(spec.seed)
    inf = spec.inference
    localizer = Localizer(count, width=inf.width, blocks=inf.blocks, input_transform=inf.input_transform,
                          layers=inf.layers)
    trainer = Trainer(unit, scaled_model(rf, s), localizer, TrainConfig.from_spec(spec), fixed=placement,
                      seed=spec.seed, device=dev)
    if resume is not None:
        trainer.load_state_dict(resume)
    if not trainer.run(_without_snapshots(callback)):
        raise Cancelled(trainer.state_dict())
    trainer.recalibrate_batchnorm(spec.training.bn_recalibration)
    dbm = same_floor_dbm(fit, test.rssi, floor)
    powers = torch.as_tensor(model_power(dbm, reference_dbm(fit), rf.saturation), dtype=torch.float32,
                             device=dev)
    with torch.no_grad():
        unit_xy = trainer.predictor()(powers).double().cpu().numpy()
    metrics = {"sim_to_real_iterations": trainer.iteration,
               "sim_to_real_final_mse": trainer.history["mse"][-1] if trainer.history.get("mse") else None,
               "sim_to_real_noise_std": rf.noise_std}
    return unit_xy * s + origin, metrics, dict(trainer.history)


def _without_snapshots(callback):
    """The run's callback less the placement snapshots: the placement is the survey's
    fixed transmitters, and the trainer's are in the unit frame, not the plan's metres."""
    if callback is None:
        return None
    return lambda kind, iteration, payload: None if kind == "snapshot" else callback(kind, iteration, payload)
