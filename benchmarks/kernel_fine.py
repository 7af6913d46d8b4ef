"""Seed 003 fine-grained localization: n = 100 with 400 unknowns and 100 discs (target < 2 s),
and the mean error for n = 25, 64, 100 next to the paper's 0.47 (n=25) and 0.39 (n=64)."""

from __future__ import annotations

import time

import numpy as np

import _common  # noqa: F401
from _common import report
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec

PAPER = {25: 0.47, 64: 0.39}


def main():
    spec = parse_spec({"kind": "network-localization", "network": {"base_sensors": 100, "discs_per_side": 10}})
    started = time.perf_counter()
    run_experiment(spec)
    seconds = time.perf_counter() - started
    report("kernel_fine_n100", unknowns=400, discs=100, seconds=seconds, target_seconds=2.0,
           ratio_to_target=seconds / 2.0)
    for n in (25, 64, 100):
        for kernel in ("first-tier", "second-tier", "third-tier"):
            errors = []
            for seed in range(5):
                spec = parse_spec({"kind": "network-localization", "seed": seed,
                                   "network": {"base_sensors": n, "kernel": kernel, "radius": 2.5}})
                errors.append(run_experiment(spec)["metrics"]["mean_error"])
            paper = PAPER.get(n)
            report(f"kernel_fine_n{n}_{kernel}", mean_error=float(np.mean(errors)), seeds=5,
                   paper=paper if paper else "-", ratio_to_paper=float(np.mean(errors)) / paper if paper else "-")


if __name__ == "__main__":
    main()
