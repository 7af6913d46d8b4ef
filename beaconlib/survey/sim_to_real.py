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
Real readings enter as model power, 10^((dBm - ref_dbm) / 10), not heard = 0. In a building
of several floors (a fitted floor term, known floors) there is one localizer per floor, on
the simulator with the fit's floor attenuation factor (``floor_models``)."""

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
                   saturation=rf.saturation, dmin=rf.dmin / s, floor_db=rf.floor_db)


def floor_models(fit: PathLossFit, train: Survey, floor: np.ndarray | None, s: float) -> dict | None:
    """floor -> (floors crossed to each transmitter (T,), heights between (T,) in units of
    ``s``, or None) for each floor in ``floor`` (the test points' estimated floors): the
    simulator of a receiver on that floor. None (one model for every point, as without
    floors) unless the fit has a floor term and the floors are known. A floor's receiver
    height is the median of its training points' (of them all where it has none), as in
    ranging; heights enter where the fit used them."""
    if fit.floor_db is None or floor is None or fit.transmitter_floor is None:
        return None
    heights = train.z is not None and fit.transmitter_z is not None
    out = {}
    for f in np.unique(floor).tolist():
        crossed = np.abs(f - np.asarray(fit.transmitter_floor, dtype=np.float64))
        vertical = None
        if heights:
            mine = np.asarray(train.floor) == f if train.floor is not None else np.zeros(len(train), bool)
            z = float(np.median(train.z[mine] if mine.any() else train.z))
            vertical = np.abs(z - np.asarray(fit.transmitter_z, dtype=np.float64)) / s
        out[f] = (crossed, vertical)
    return out


def sim_to_real(spec: ExperimentSpec, fit: PathLossFit, train: Survey, test: Survey, plan: FloorPlan | None, *,
                floor: np.ndarray | None = None, callback=None, resume: dict | None = None,
                device: str | None = None) -> tuple[np.ndarray, dict, dict]:
    """(estimates (N, 2) in metres, metrics, training history): trained over ``train``'s
    box, asked for ``test``'s readings (its positions are not read). ``fit`` must be shared
    (``rf_model``). Where the fit has a floor term and ``floor`` (each test point's floor,
    estimated) is given, one localizer per floor is trained on the simulator with the
    transmitters of the other floors ``floor_db`` per floor weaker (and 3-D distances
    where the heights are known: ``floor_models``), one floor after the other, each with
    the training section's iterations; each test point is asked of its floor's, with its
    readings as heard (a transmitter on another floor is faint or not heard in both).
    Else one localizer, the readings unchanged. A callback that returns True stops with
    ``Cancelled(state)``, and ``resume`` is such a state (several floors: the finished
    floors' states and the current one's)."""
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
    inf = spec.inference

    def trainer(crossed=None, vertical=None) -> Trainer:
        torch.manual_seed(spec.seed)
        localizer = Localizer(count, width=inf.width, blocks=inf.blocks, input_transform=inf.input_transform,
                              layers=inf.layers)
        return Trainer(unit, scaled_model(rf, s), localizer, TrainConfig.from_spec(spec), fixed=placement,
                       seed=spec.seed, device=dev, floors=crossed, vertical=vertical)

    def estimate(t: Trainer, rssi: np.ndarray) -> np.ndarray:
        powers = torch.as_tensor(model_power(rssi, reference_dbm(fit), rf.saturation), dtype=torch.float32,
                                 device=dev)
        with torch.no_grad():
            return t.predictor()(powers).double().cpu().numpy() * s + origin

    models = floor_models(fit, train, floor, s)
    if models is None:
        t = trainer()
        if resume is not None:
            t.load_state_dict(resume)
        if not t.run(_without_snapshots(callback)):
            raise Cancelled(t.state_dict())
        t.recalibrate_batchnorm(spec.training.bn_recalibration)
        return estimate(t, test.rssi), _metrics([t], rf), dict(t.history)

    finished = dict((resume or {}).get("floors_done", {}))
    estimates, trained = np.full((len(test), 2), np.nan), []
    for f, (crossed, vertical) in models.items():
        t = trainer(crossed, vertical)
        key = repr(f)
        if key in finished:
            t.load_state_dict(finished[key])  # trained and recalibrated before the stop
        else:
            if resume is not None and resume.get("floor") == key:
                t.load_state_dict(resume["trainer"])

            def wrap(state, key=key):
                return {"floors_done": dict(finished), "floor": key, "trainer": state}

            if not t.run(_floor_callback(callback, wrap)):
                raise Cancelled(wrap(t.state_dict()))
            t.recalibrate_batchnorm(spec.training.bn_recalibration)
            finished[key] = t.state_dict()
        mine = np.asarray(floor) == f
        estimates[mine] = estimate(t, test.rssi[mine])
        trained.append(t)
    return estimates, {**_metrics(trained, rf), "sim_to_real_floors": len(models)}, dict(trained[0].history)


def _metrics(trained: list[Trainer], rf: RFModel) -> dict:
    mse = [t.history["mse"][-1] for t in trained if t.history.get("mse")]
    return {"sim_to_real_iterations": trained[0].iteration,
            "sim_to_real_final_mse": float(np.mean(mse)) if mse else None,
            "sim_to_real_noise_std": rf.noise_std}


def _without_snapshots(callback):
    """The run's callback less the placement snapshots: the placement is the survey's
    fixed transmitters, and the trainer's are in the unit frame, not the plan's metres."""
    if callback is None:
        return None
    return lambda kind, iteration, payload: None if kind == "snapshot" else callback(kind, iteration, payload)


def _floor_callback(callback, wrap):
    """``_without_snapshots`` for one floor's trainer: its checkpoints carry the finished
    floors (``wrap``)."""
    inner = _without_snapshots(callback)
    if inner is None:
        return None
    return lambda kind, iteration, payload: inner(kind, iteration, wrap(payload) if kind == "checkpoint" else payload)
