"""Seed 003 coarse localization (Sec. 5.1): examples/network_coarse.json, 15 x 15 base sensors
on the exact grid and 100 x 100 test sensors (N = 10,225), first-tier kernel, sigma = 1,
tau = 0. Targets: under 60 s and under 1 GB peak RSS (the process's, printed by ``report``).
Fig. 4(a) gives a test error of 0.27 for this set-up (R = 2, Gaussian kernel, sigma = 1).
Run it in a fresh process (peak RSS is the process's maximum)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import _common  # noqa: F401
from _common import report
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "network_coarse.json"
PAPER_TEST_ERROR = 0.27  # Fig. 4(a)


def main():
    spec = parse_spec(json.loads(EXAMPLE.read_text()))
    started = time.perf_counter()
    m = run_experiment(spec)["metrics"]
    seconds = time.perf_counter() - started
    report("kernel_coarse_15x15", sensors=m["num_base_sensors"] + m["num_unknown"], seconds=seconds,
           target_seconds=60.0, test_error=m["test_error"], paper_test_error=PAPER_TEST_ERROR,
           failure_rate=m["failure_rate"], delta=m["delta"], support_vectors=m["support_vectors"])


if __name__ == "__main__":
    main()
