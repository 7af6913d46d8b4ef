"""Seed 003 coarse localization (Sec. 5.1): examples/network_coarse.json, 15 x 15 base sensors
on the exact grid and 100 x 100 test sensors (N = 10,225), first-tier kernel, sigma = 1,
tau = 0. Targets: under 60 s and under 1 GB peak RSS (the process's, printed by ``report``).
Fig. 4(a) gives a test error of 0.27 for this set-up (R = 2, Gaussian kernel, sigma = 1).
Run it in a fresh process (peak RSS is the process's maximum).

``--offsets N`` runs the example with the base grid at N x N offsets in its cells
(``network.base_offset`` (i/N, j/N)) and prints the test error's median and range over them
beside the cell-centre grid's (0.5), without an intercept (the example's literal Eq. 2-4
form) and with one: where the grid sits moves the error (issue 26), so the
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
    """The coarse test error at count x count base-grid offsets, in the literal form (no
    intercept, the example's) and with an intercept, beside the cell-centre grid's."""
    base = json.loads(EXAMPLE.read_text())
    errors: dict[bool, dict] = {False: {}, True: {}}
    for intercept in (False, True):
        for i in range(count):
            for j in range(count):
                network = {**base["network"], "base_offset": [i / count, j / count], "intercept": intercept}
                errors[intercept][(i, j)] = run_experiment(parse_spec({**base, "network": network}))["metrics"]["test_error"]
    for intercept in (False, True):
        values = sorted(errors[intercept].values())
        centre = run_experiment(parse_spec({**base, "network": {**base["network"], "intercept": intercept}}))
        print(f"coarse test error, {'with' if intercept else 'without'} intercept, over {len(values)} base-grid "
              f"offsets ({count} x {count}): median {float(np.median(values)):.3f}, range "
              f"{values[0]:.3f}-{values[-1]:.3f}; cell centres (0.5) {centre['metrics']['test_error']:.3f}; "
              f"paper {PAPER_TEST_ERROR}")
    print("offset: test error without / with intercept")
    for (i, j), e in sorted(errors[False].items()):
        print(f"  ({i / count:.3f}, {j / count:.3f}): {e:.3f} / {errors[True][(i, j)]:.3f}")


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
