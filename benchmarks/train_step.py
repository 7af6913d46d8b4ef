"""Training-step throughput at the paper size (width 1024, batch 1000) and the quick preset:
iterations/s and achieved GFLOP/s, as a ratio to torch's fp32 matmul GFLOP/s measured here.

Usage: python benchmarks/train_step.py [--device cuda] [--steps N]"""

from __future__ import annotations

import argparse

import torch

import _common  # noqa: F401  (sys.path)
from _common import best_seconds, matmul_gflops, report
from beaconlib.nbp.run import build_trainer
from beaconlib.sim.maps import load_map
from beaconlib.specs import parse_spec


def measure(preset: str, device: str, steps: int, compiled: bool = False) -> tuple[float, float]:
    spec = parse_spec({"preset": preset, "placement": {"kind": "learned"},
                       "training": {"iterations": 10**6, "compile": compiled}})
    trainer = build_trainer(spec, load_map("map1"), torch.device(device))
    for _ in range(3):
        trainer.step()

    def step():
        trainer.step()
        if device == "cuda":
            torch.cuda.synchronize()

    seconds = best_seconds(step, steps)
    # forward + backward of the MLP ~ 3x the forward multiply-adds
    flops = 3 * trainer.localizer.flops_per_sample() * spec.training.batch_size
    return 1.0 / seconds, flops / seconds / 1e9


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=0)
    args = parser.parse_args()
    peak = matmul_gflops(device=args.device)
    report("matmul_fp32", device=args.device, gflops=peak, threads=torch.get_num_threads())
    for preset, steps in (("paper", args.steps or 5), ("quick", args.steps or 50)):
        for compiled in (False, True):
            its, gflops = measure(preset, args.device, steps, compiled)
            report(f"train_step_{preset}" + ("_compiled" if compiled else ""), iterations_per_s=its,
                   gflops=gflops, ratio_to_matmul_peak=gflops / peak, hours_for_1e6_iterations=1e6 / its / 3600)


if __name__ == "__main__":
    main()
