"""The evaluation protocol of the seed-000 code, streamed so memory stays flat.

Test grid ``offset + k * step`` in x and y, ``draws`` noise/phase draws per point, hard
placement. RMSE = sqrt(mean squared error over points and draws); Max Error =
sqrt(mean over blocks of ``block`` draws of: mean over points of the max squared error in
the block). Mean / median / P75 / P90 of the Euclidean error come from a fixed-bin histogram
(no per-sample storage), the error map is the per-point RMSE."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch

from beaconlib import interrupt
from beaconlib.sim.geometry import crossing_lattice
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel

Predictor = Callable[[torch.Tensor], torch.Tensor]
EVAL_SEED_OFFSET = 1_000_003  # evaluation draws never reuse the training stream


@dataclass(frozen=True)
class EvalConfig:
    """The error-map protocol (grid step and offset, noise draws per point, the evaluation
    block), from the spec's ``evaluation`` section (``from_spec``)."""

    step: float
    offset: float
    draws: int
    block: int
    phase_draws: str = "sliced"  # or "continuous" (propagation.RFModel.powers)
    chunk_samples: int = 65_536  # points x draws per forward pass

    @classmethod
    def from_spec(cls, spec) -> EvalConfig:
        e = spec.evaluation
        return cls(step=e.step, offset=e.offset, draws=e.draws, block=e.block, phase_draws=e.phase_draws)


def eval_generator(seed: int, device: str | torch.device = "cpu") -> torch.Generator:
    return torch.Generator(device=device).manual_seed(seed + EVAL_SEED_OFFSET)


@dataclass
class EvalResult:
    metrics: dict[str, float]
    error_map: np.ndarray  # (ny, nx) per-point RMSE
    xs: np.ndarray
    ys: np.ndarray

    def error_map_dict(self) -> dict:
        return {"x": self.xs.tolist(), "y": self.ys.tolist(), "values": self.error_map.tolist(), "metric": "rmse"}


def evaluation_grid(plan: FloorPlan, config: EvalConfig):
    lattice = crossing_lattice(plan, config.step, config.offset)
    return lattice.xs, lattice.ys, lattice.points


@torch.no_grad()
def evaluate(
    plan: FloorPlan,
    rf: RFModel,
    positions: np.ndarray,
    assignment: torch.Tensor,
    predict: Predictor,
    config: EvalConfig,
    generator: torch.Generator,
    device: str | torch.device = "cpu",
) -> EvalResult:
    """Evaluate ``predict`` on beacons at ``positions`` (B, 2) with (B, C) ``assignment``."""
    lattice = crossing_lattice(plan, config.step, config.offset, sites=positions)
    points = lattice.points.to(device)
    sites = torch.as_tensor(np.array(positions), dtype=torch.float32, device=device)
    assignment = assignment.to(device)
    num_points = len(points)
    draws = config.draws
    block = max(1, min(config.block, draws))
    num_blocks = math.ceil(draws / block)
    sq_sum = torch.zeros(num_points, dtype=torch.float64, device=device)
    block_max = torch.zeros((num_blocks, num_points), dtype=torch.float64, device=device)
    diag = math.hypot(plan.width, plan.height)
    bins = 20_000
    hist = torch.zeros(bins, dtype=torch.float64, device=device)
    err_sum = 0.0
    points_per_chunk = max(1, config.chunk_samples // block)
    for start in range(0, num_points, points_per_chunk):
        idx = slice(start, start + points_per_chunk)
        pts = points[idx]
        amps = rf.amplitudes_from(pts, sites, lattice.counts[idx].to(device))
        for b in range(num_blocks):
            interrupt.check()
            reps = min(block, draws - b * block)
            powers = rf.powers(amps.repeat(reps, 1), assignment, generator, draws=config.phase_draws)
            pred = predict(powers).double()
            sq = ((pred - pts.double().repeat(reps, 1)) ** 2).sum(-1).view(reps, -1)
            sq_sum[idx] += sq.sum(0)
            block_max[b, idx] = sq.amax(0)
            err = sq.sqrt().flatten()
            err_sum += float(err.sum())
            hist += torch.histc(err.clamp(max=diag), bins=bins, min=0.0, max=diag)
    total = num_points * draws
    per_point = (sq_sum / draws).sqrt()
    cdf = hist.cumsum(0) / hist.sum()
    width = diag / bins

    def percentile(q):
        return float((torch.searchsorted(cdf, torch.tensor(q, dtype=cdf.dtype, device=device)) + 0.5) * width)

    metrics = {
        "rmse": float((sq_sum.sum() / total).sqrt()),
        "max_error": float(block_max.mean(1).mean().sqrt()),
        "mean_error": err_sum / total,
        "median_error": percentile(0.5),
        "p75_error": percentile(0.75),
        "p90_error": percentile(0.90),
        "num_beacons": len(positions),
        "eval_points": num_points,
        "eval_draws": draws,
    }
    return EvalResult(
        metrics=metrics,
        error_map=per_point.view(len(lattice.ys), len(lattice.xs)).cpu().numpy(),
        xs=lattice.xs,
        ys=lattice.ys,
    )


MAX_FAILURE_SETS = 64  # beacon sets failed at once that are tried (all of them where there are no more)


def failure_sets(count: int, k: int, seed: int) -> list[tuple[int, ...]]:
    """The sets of ``k`` beacons (indices into a placement of ``count``) that the failure
    analysis fails at once: each beacon in turn for k = 1; every k-set where there are at
    most ``MAX_FAILURE_SETS``; else that many distinct k-sets drawn with ``seed`` (sorted).
    The bound and the localizer are scored on the same sets."""
    k = min(k, count)
    if k <= 1:
        return [(i,) for i in range(count)]
    if math.comb(count, k) <= MAX_FAILURE_SETS:
        return list(itertools.combinations(range(count), k))
    rng, found = np.random.default_rng([seed, count, k]), set()
    while len(found) < MAX_FAILURE_SETS:
        found.add(tuple(sorted(int(i) for i in rng.choice(count, size=k, replace=False))))
    return sorted(found)


def failure_errors(plan: FloorPlan, rf: RFModel, positions: np.ndarray, assignment: torch.Tensor,
                   predict: Predictor, config: EvalConfig, seed: int, draws: int,
                   device: str | torch.device = "cpu", k: int = 1) -> dict:
    """The localizer's RMSE with each set of ``failure_sets`` failed (their assignment rows
    zeroed: they send nothing; the localizer is the one trained with every beacon), over
    ``draws`` draws a point, every failure with the same random stream; and, as the
    like-for-like reference, the RMSE with none failed under the same draws."""
    cfg = replace(config, draws=draws, block=draws)
    def rmse(a):
        return evaluate(plan, rf, positions, a, predict, cfg, eval_generator(seed, device), device)\
            .metrics["rmse"]
    sets = failure_sets(len(positions), k, seed)
    out = []
    for chosen in sets:
        failed = assignment.clone()
        failed[list(chosen)] = 0
        out.append(rmse(failed))
    found = {"rmse": out, "none_rmse": rmse(assignment)}
    if k > 1:
        found.update(k=k, sets=[list(c) for c in sets])
    return found


MAX_FAILURE_BEACONS = 64  # placements beyond this are not analysed beacon by beacon


def failure_part(spec, plan: FloorPlan, rf: RFModel, placement, predict: Predictor,
                 device: str | torch.device = "cpu") -> tuple[dict | None, dict]:
    """A result's ``failures`` section (``rmse`` per beacon, or per set of
    ``evaluation.failure_k`` beacons, failed; ``none_rmse``) and the
    metrics ``failure_worst_rmse`` / ``failure_mean_rmse`` / ``failure_none_rmse``, for a
    placement of 1 to ``MAX_FAILURE_BEACONS`` beacons when ``evaluation.failure_draws`` is
    not 0; else (None, {})."""
    draws = spec.evaluation.failure_draws
    if not draws or not 0 < len(placement.positions) <= MAX_FAILURE_BEACONS:
        return None, {}
    found = failure_errors(plan, rf, placement.positions, placement.assignment(), predict,
                           EvalConfig.from_spec(spec), spec.seed, draws, device, k=spec.evaluation.failure_k)
    metrics = {"failure_worst_rmse": max(found["rmse"]), "failure_mean_rmse": float(np.mean(found["rmse"])),
               "failure_none_rmse": found["none_rmse"]}
    if found.get("k"):
        metrics["failure_k"] = found["k"]
    return found, metrics
