"""Kind ``localization``: a placement (learned or fixed) with an inference method on a map."""

from __future__ import annotations

import time
from contextlib import nullcontext

import torch

from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.grouping import Member
from beaconlib.interrupt import stop_when
from beaconlib.nbp.beacon_layer import BeaconLayer
from beaconlib.nbp.group import GroupTrainer, NotExact
from beaconlib.nbp.localizer import Localizer
from beaconlib.nbp.training import TrainConfig, Trainer, resolve_device
from beaconlib.placement.run import design_document, optimized_design, resolve_placement
from beaconlib.sim.evaluation import EvalConfig, eval_generator, evaluate, failure_part
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel
from beaconlib.specs import ExperimentSpec

__all__ = ["build_trainer", "evaluate_trained", "run_localization", "run_localization_group"]


def build_trainer(spec: ExperimentSpec, plan: FloorPlan, device: torch.device) -> Trainer:
    p, inf = spec.placement, spec.inference
    torch.manual_seed(spec.seed)  # localizer weight initialisation
    init = torch.Generator().manual_seed(spec.seed)
    localizer = Localizer(spec.channels, width=inf.width, blocks=inf.blocks, input_transform=inf.input_transform,
                          layers=inf.layers)
    config = TrainConfig.from_spec(spec)
    rf = RFModel.from_spec(spec)
    if p.kind == "learned":
        layer = BeaconLayer(
            plan.num_sites, spec.channels, relaxation=p.relaxation, budget=p.budget,
            init_std=p.init_std, init_none_bias=p.init_none_bias, generator=init,
        )
        design = None
        if p.init == "optimized":  # the warm start: the engine's layout as the logits' prior
            found = optimized_design(spec, plan, count=p.count or p.budget, rf=rf)
            warm_start(layer, plan, found.positions, found.channel)
            design = design_document(found)
        trainer = Trainer(plan, rf, localizer, config, beacon_layer=layer, seed=spec.seed, device=device)
    else:
        fixed, design = resolve_placement(spec, plan, rf)
        trainer = Trainer(plan, rf, localizer, config, fixed=fixed, seed=spec.seed, device=device)
    trainer.design = design  # the engine's answer (optimized placement or warm start), for the result
    return trainer


WARM_LOGIT = 3.0  # at alpha = 1 a chosen (site, channel) starts at p = e^3 / (e^3 + C): 0.72 with 8 channels


def warm_start(layer: BeaconLayer, plan: FloorPlan, positions, channel) -> None:
    """Logits that start the layer at a layout: ``WARM_LOGIT`` on the chosen channel of the
    chosen sites and on "no beacon" everywhere else, the random init kept on top."""
    with torch.no_grad():
        chosen = torch.zeros(plan.num_sites, dtype=torch.long)  # 0: no beacon
        sites = torch.as_tensor(plan.snap(positions), dtype=torch.long)
        chosen[sites] = torch.as_tensor(channel, dtype=torch.long) + 1
        layer.logits[torch.arange(plan.num_sites), chosen] += WARM_LOGIT


def run_localization(spec: ExperimentSpec, plan: FloorPlan, *, callback=None, resume=None, device=None) -> dict:
    """A ``localization`` spec: the learned placement and localizer trained together, or a
    baseline localizer on the spec's fixed placement."""
    dev = resolve_device(device or spec.training.device)
    trainer = build_trainer(spec, plan, dev)
    if resume is not None:
        trainer.load_state_dict(resume)
    finished = trainer.run(callback)
    if not finished:
        raise Cancelled(trainer.state_dict())
    return evaluate_trained(spec, plan, trainer, dev)


def run_localization_group(members: list[Member], plan: FloorPlan, *, on_leave=None,
                           device=None) -> list[dict | Exception]:
    """Several ``localization`` members (``beaconlib.Member``) with a learned localizer,
    trained as one (``beaconlib.nbp.group``): per member, its result document part (the same
    as ``run_localization`` gives it alone, plus ``environment.group_size``), the
    ``Cancelled`` (with its state) that stopped it, or the exception that ended it — one
    member's failure (its build, its resume, its training step, its evaluation) is its own.
    Members resumed from checkpoints must be at the same iteration. A member's ``stop``
    stops its build and its evaluation (its callback stops its training); ``on_leave(i,
    outcome)``: told of a member that leaves the group before the end. Members the batched
    localizer cannot give their numbers bit for bit (``NotExact``) train alone, one after
    another."""
    n = len(members)
    dev = resolve_device(device or members[0].spec.training.device) if members else None
    out: list[dict | Exception | None] = [None] * n
    trainers: dict[int, Trainer] = {}
    for i, member in enumerate(members):
        try:
            with stop_when(member.stop) if member.stop is not None else nullcontext():
                trainer = build_trainer(member.spec, plan, dev)
                if member.resume is not None:
                    trainer.load_state_dict(member.resume)
            trainers[i] = trainer
        except Exception as exc:  # Cancelled included: a stop during the build has no state yet
            out[i] = exc
    order = list(trainers)
    try:
        group = GroupTrainer([trainers[i] for i in order]) if len(order) > 1 else None
    except NotExact:
        group = None
    if group is not None:
        left = None if on_leave is None else (lambda k, outcome: on_leave(order[k], outcome))
        finished = dict(zip(order, group.run([members[i].callback for i in order], on_leave=left), strict=True))
    else:  # one member, or members the batch would not reproduce: each alone
        finished = {i: _alone(trainers[i], members[i].callback) for i in order}
    for i in order:
        done, trainer = finished[i], trainers[i]
        if isinstance(done, Exception):
            out[i] = done
            continue
        if not done:
            out[i] = Cancelled(trainer.state_dict())
            continue
        stop = members[i].stop
        try:
            with stop_when(stop) if stop is not None else nullcontext():
                result = evaluate_trained(members[i].spec, plan, trainer, dev)
        except Exception as exc:  # Cancelled (with the trained state) or this member's failure
            out[i] = exc
            continue
        result["environment"]["group_size"] = len(order) if group is not None else 1
        out[i] = result
    return out


def _alone(trainer: Trainer, callback) -> bool | Exception:
    try:
        return trainer.run(callback)
    except Exception as exc:
        return exc


def evaluate_trained(spec: ExperimentSpec, plan: FloorPlan, trainer: Trainer, dev: torch.device) -> dict:
    """The trained run's evaluation and its part of the result document."""
    placement = trainer.placement()
    if len(placement.positions) == 0:
        raise BeaconLabError("placement.regularizer.lambda0", "the learned placement kept no beacon: a smaller "
                             "lambda0 (or a faster decay, eta) keeps some")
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
    failures, failure_metrics = failure_part(spec, plan, trainer.rf, placement, trainer.predictor(), dev)
    history = dict(trainer.history)
    return {
        "metrics": {
            **evaluated.metrics,
            **failure_metrics,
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
        "environment": {"device": str(dev)},
        **({"design": trainer.design} if getattr(trainer, "design", None) else {}),
        **({"failures": failures} if failures else {}),
    }
