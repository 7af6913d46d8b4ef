"""Sweeps trained as one model (``beaconlib.nbp.group``) against one run at a time, in one
process: runs per hour of a quick sweep of 4 and 8 members, the grouped step against its
matmuls alone (a floor measured in the same run), and peak RSS.

For each group size K: K quick-preset trainers (learned placement and localizer, map1,
seeds 0..K-1). ``step_ms_per_member`` is the best-of timing of one group step divided by K
(K = 1: ``Trainer.step``, eager, and compiled as the quick preset does); ``gemm_floor_ms``
is the time of the step's matrix products alone, batched as the group runs them (each
layer's forward product and the two products of its backward), best-of too; their ratio is
``step_over_gemm``. Runs per hour = 3600 / (iterations x step per member + one member's
evaluation, measured once here: it runs per member, grouped or not). The machine is shared,
so every figure is the best of several timings and the ratios compare figures of this run.

Usage: python benchmarks/sweep_throughput.py [--device cuda] [--sizes 1,4,8] [--steps 5]"""

from __future__ import annotations

import argparse
import time

import torch

import _common  # noqa: F401  (sys.path)
from _common import best_seconds, report
from beaconlib.nbp.group import GroupTrainer
from beaconlib.nbp.run import build_trainer, evaluate_trained
from beaconlib.sim.maps import load_map
from beaconlib.specs import parse_spec

ITERATIONS = 40_000  # the quick preset's


def quick_spec(seed: int, compiled: bool = False):
    return parse_spec({"preset": "quick", "seed": seed, "placement": {"kind": "learned"},
                       "training": {"iterations": ITERATIONS, "compile": compiled}})


def gemm_floor(trainer, size: int, device: str, calls: int) -> float:
    """Seconds of one step's matrix products for ``size`` members, batched."""
    n = trainer.config.batch_size
    shapes = [(m.in_features, m.out_features) for m in trainer.localizer.modules() if isinstance(m, torch.nn.Linear)]
    operands = []
    for fan_in, fan_out in shapes:
        x, w, g = (torch.randn(size, n, fan_in, device=device), torch.randn(size, fan_in, fan_out, device=device),
                   torch.randn(size, n, fan_out, device=device))
        operands += [(x, w), (g, w.transpose(1, 2)), (x.transpose(1, 2), g)]  # forward, grad input, grad weight

    def products():
        for a, b in operands:
            torch.bmm(a, b)
        if device == "cuda":
            torch.cuda.synchronize()

    return best_seconds(products, calls=calls, repeats=7)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--sizes", default="1,4,8")
    parser.add_argument("--steps", type=int, default=5)
    args = parser.parse_args()
    dev = torch.device(args.device)
    plan = load_map("map1")
    sizes = [int(s) for s in args.sizes.split(",")]
    report("setup", device=args.device, threads=torch.get_num_threads(), iterations=ITERATIONS, preset="quick",
           map="map1", placement="learned")

    def sync():
        if args.device == "cuda":
            torch.cuda.synchronize()

    single = build_trainer(quick_spec(0), plan, dev)
    compiled = build_trainer(quick_spec(0, compiled=True), plan, dev)
    for t in (single, compiled):
        for _ in range(3):
            t.step()  # warm up (and compile)
    step_eager = best_seconds(lambda: (single.step(), sync()), calls=args.steps * 2, repeats=7)
    step_compiled = best_seconds(lambda: (compiled.step(), sync()), calls=args.steps * 2, repeats=7)
    started = time.perf_counter()
    evaluate_trained(quick_spec(0), plan, single, dev)
    eval_seconds = time.perf_counter() - started
    floor1 = gemm_floor(single, 1, args.device, args.steps * 2)
    sequential = 3600 / (ITERATIONS * min(step_eager, step_compiled) + eval_seconds)
    report("one_at_a_time", step_ms_eager=step_eager * 1e3, step_ms_compiled=step_compiled * 1e3,
           gemm_floor_ms=floor1 * 1e3, step_over_gemm=step_eager / floor1, eval_seconds=eval_seconds,
           runs_per_hour=sequential)
    for size in sizes:
        if size == 1:
            continue
        group = GroupTrainer([build_trainer(quick_spec(seed), plan, dev) for seed in range(size)])
        for _ in range(2):
            group.step()
        step = best_seconds(lambda g=group: (g.step(), sync()), calls=args.steps, repeats=7) / size
        floor = gemm_floor(single, size, args.device, args.steps) / size
        grouped = 3600 / (ITERATIONS * step + eval_seconds)
        report(f"grouped_{size}", step_ms_per_member=step * 1e3, gemm_floor_ms_per_member=floor * 1e3,
               step_over_gemm=step / floor, runs_per_hour=grouped, ratio_to_one_at_a_time=grouped / sequential)
        del group


if __name__ == "__main__":
    main()
