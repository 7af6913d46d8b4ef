"""Kind ``localization``: a placement (learned or fixed) with an inference method on a map."""

from __future__ import annotations

import time

import torch

from beaconlib.baselines.runner import run_baseline
from beaconlib.errors import Cancelled
from beaconlib.evaluation import EvalConfig, eval_generator, evaluate
from beaconlib.localizer import Localizer
from beaconlib.maps import FloorPlan
from beaconlib.placement import BeaconLayer
from beaconlib.propagation import RFModel
from beaconlib.runnable import fixed_placement
from beaconlib.schedules import Schedule
from beaconlib.specs import ExperimentSpec
from beaconlib.training import TrainConfig, Trainer, resolve_device

__all__ = ["build_trainer", "fixed_placement", "rf_model", "run_localization"]


def rf_model(spec: ExperimentSpec) -> RFModel:
    return RFModel(spec.propagation.preset, **spec.propagation.overrides())


def build_trainer(spec: ExperimentSpec, plan: FloorPlan, device: torch.device) -> Trainer:
    t, p, inf = spec.training, spec.placement, spec.inference
    torch.manual_seed(spec.seed)  # localizer weight initialisation
    init = torch.Generator().manual_seed(spec.seed)
    localizer = Localizer(spec.channels, width=inf.width, blocks=inf.blocks, input_transform=inf.input_transform)
    reg = p.regularizer
    schedule = Schedule(
        iterations=t.iterations, alpha_max=t.alpha_max, alpha_power=t.alpha_power,
        hard_fraction=t.hard_fraction, lambda0=reg.lambda0, eta=reg.eta,
        decay_fraction=reg.decay_fraction, lambda_floor=reg.floor, lr_decay_start=t.lr_decay_start,
    )
    config = TrainConfig(
        iterations=t.iterations, batch_size=t.batch_size, lr=t.lr, momentum=t.momentum,
        clip=t.clip, placement_optimizer=t.placement_optimizer, placement_lr=t.placement_lr,
        phases=t.phases, compile=t.compile, lattice_step=t.lattice_step, log_every=t.log_every, snapshot_every=t.snapshot_every,
        checkpoint_every=t.checkpoint_every, schedule=schedule,
    )
    if p.kind == "learned":
        layer = BeaconLayer(
            plan.num_sites, spec.channels, relaxation=p.relaxation, budget=p.budget,
            init_std=p.init_std, init_none_bias=p.init_none_bias, generator=init,
        )
        return Trainer(plan, rf_model(spec), localizer, config, beacon_layer=layer, seed=spec.seed, device=device)
    fixed = fixed_placement(spec, plan)
    return Trainer(plan, rf_model(spec), localizer, config, fixed=fixed, seed=spec.seed, device=device)


def run_localization(spec, plan, *, callback=None, resume=None, device=None) -> dict:
    dev = resolve_device(device or spec.training.device)
    if spec.inference.kind != "learned":
        result = run_baseline(spec, plan, fixed_placement(spec, plan), rf_model(spec), callback=callback)
        result["_device"] = "cpu"
        return result
    trainer = build_trainer(spec, plan, dev)
    if resume is not None:
        trainer.load_state_dict(resume)
    finished = trainer.run(callback)
    if not finished:
        raise Cancelled(trainer.state_dict())
    placement = trainer.placement()
    started = time.perf_counter()
    try:
        trainer.recalibrate_batchnorm(spec.training.bn_recalibration)
        evaluated = evaluate(
            plan, trainer.rf, placement.positions, placement.assignment(), trainer.predictor(),
            EvalConfig.from_spec(spec), eval_generator(spec.seed, dev), device=dev,
        )
    except Cancelled as stop:  # stopped in the evaluation: resume from the trained state
        raise Cancelled(stop.state if stop.state is not None else trainer.state_dict()) from None
    eval_seconds = time.perf_counter() - started
    history = dict(trainer.history)
    return {
        "metrics": {
            **evaluated.metrics,
            "final_mse": history["mse"][-1] if history.get("mse") else None,
            "iterations": trainer.iteration,
        },
        "placement": placement.to_dict(),
        "error_map": evaluated.error_map_dict(),
        "history": history,
        "timing": {
            "train_seconds": trainer.train_seconds,
            "eval_seconds": eval_seconds,
            "iterations_per_second": trainer.iteration / max(trainer.train_seconds, 1e-9),
        },
        "_device": str(dev),
        "_trainer": trainer,
    }
