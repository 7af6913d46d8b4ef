"""Seed 003 coarse localization (Sec. 5.1): examples/network_coarse.json, 15 x 15 base sensors
on the exact grid and 100 x 100 test sensors (N = 10,225), first-tier kernel, sigma = 1,
tau = 0. Targets: under 60 s and under 1 GB peak RSS (the process's, printed by ``report``).
Fig. 4(a) gives a test error of 0.27 for this set-up (R = 2, Gaussian kernel, sigma = 1).
Run it in a fresh process (peak RSS is the process's maximum).

``--offsets N`` runs the example with the base grid at N x N offsets in its cells
(``network.base_offset`` (i/N, j/N), and ((i + 1/2)/N, (j + 1/2)/N)) and prints the test
error's median and range over them beside the cell-centre grid's (0.5), without an intercept
(the example's literal Eq. 2-4 form) and with one: where the grid sits moves the error
(issue 26), so the coarse study is reported over offsets rather than at one."""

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
    """The coarse test error over two grids of count x count base-grid offsets, (i/N, j/N)
    (which holds the cell centre, 0.5, for an even N) and ((i + 1/2)/N, (j + 1/2)/N) (which
    does not), in the literal form (no intercept, the example's) and with an intercept,
    beside the cell-centre grid's."""
    base = json.loads(EXAMPLE.read_text())

    def error(offset, intercept: bool) -> float:
        network = {**base["network"], "base_offset": offset, "intercept": intercept}
        return run_experiment(parse_spec({**base, "network": network}))["metrics"]["test_error"]

    grids = {"i/N": [i / count for i in range(count)], "(i+1/2)/N": [(i + 0.5) / count for i in range(count)]}
    errors = {(grid, intercept): {(x, y): error([x, y], intercept) for x in steps for y in steps}
              for grid, steps in grids.items() for intercept in (False, True)}
    centre = {intercept: error(None, intercept) for intercept in (False, True)}
    for (grid, intercept), table in errors.items():
        values = sorted(table.values())
        print(f"coarse test error, {'with' if intercept else 'without'} intercept, over {len(values)} base-grid "
              f"offsets {grid} ({count} x {count}): median {float(np.median(values)):.3f}, range "
              f"{values[0]:.3f}-{values[-1]:.3f}; cell centres (0.5) {centre[intercept]:.3f}; paper {PAPER_TEST_ERROR}")
    for grid in grids:
        print(f"offsets {grid}: test error without / with intercept")
        for (x, y), e in sorted(errors[(grid, False)].items()):
            print(f"  ({x:.3f}, {y:.3f}): {e:.3f} / {errors[(grid, True)][(x, y)]:.3f}")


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
