"""Seed 003 coarse localization (Sec. 5.1): examples/network_coarse.json, 15 x 15 base sensors
on the exact grid and 100 x 100 test sensors (N = 10,225), first-tier kernel, sigma = 1,
tau = 0. Targets: under 60 s and under 1 GB peak RSS (the process's, printed by ``report``).
Fig. 4(a) gives a test error of 0.27 for this set-up (R = 2, Gaussian kernel, sigma = 1).
Run it in a fresh process (peak RSS is the process's maximum).

``--offsets N`` runs the example with the base grid at N x N offsets in its cells
(``network.base_offset`` (i/N, j/N)) and prints the test error's median and range over them
beside the cell-centre grid's (0.5): where the grid sits moves the error (issue 26), so the
coarse study is reported over offsets rather than at one."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import _common  # noqa: F401
from _common import report
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "network_coarse.json"
PAPER_TEST_ERROR = 0.27  # Fig. 4(a)


def over_offsets(count: int) -> None:
    base = json.loads(EXAMPLE.read_text())
    errors = {}
    for i in range(count):
        for j in range(count):
            spec = {**base, "network": {**base["network"], "base_offset": [i / count, j / count]}}
            errors[(i, j)] = run_experiment(parse_spec(spec))["metrics"]["test_error"]
    values = sorted(errors.values())
    centre = run_experiment(parse_spec(base))["metrics"]["test_error"]
    print(f"coarse test error over {len(values)} base-grid offsets ({count} x {count}): median "
          f"{float(np.median(values)):.3f}, range {values[0]:.3f}-{values[-1]:.3f}; cell centres (0.5) {centre:.3f}; "
          f"paper {PAPER_TEST_ERROR}")
    for (i, j), e in sorted(errors.items()):
        print(f"  offset ({i / count:.3f}, {j / count:.3f}): {e:.3f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--offsets", type=int, default=None, help="N: the study over N x N base-grid offsets")
    args = parser.parse_args()
    if args.offsets:
        return over_offsets(args.offsets)
    spec = parse_spec(json.loads(EXAMPLE.read_text()))
    started = time.perf_counter()
    m = run_experiment(spec)["metrics"]
    seconds = time.perf_counter() - started
    report("kernel_coarse_15x15", sensors=m["num_base_sensors"] + m["num_unknown"], seconds=seconds,
           target_seconds=60.0, test_error=m["test_error"], paper_test_error=PAPER_TEST_ERROR,
           failure_rate=m["failure_rate"], delta=m["delta"], support_vectors=m["support_vectors"])


if __name__ == "__main__":
    main()
