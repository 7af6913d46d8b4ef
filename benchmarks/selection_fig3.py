"""Seed 002 Fig. 3: the full study (10,000 trials, four algorithms, c = 3..14)."""

from __future__ import annotations

import sys
import time

import _common  # noqa: F401
from _common import report
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec


def main():
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
    spec = parse_spec({"kind": "beacon-selection", "selection": {"trials": trials}})
    started = time.perf_counter()
    result = run_experiment(spec)
    seconds = time.perf_counter() - started
    report("selection_fig3", trials=trials, seconds=seconds, target_seconds=30, ratio_to_target=seconds / 30)
    curve = result["curve"]
    print("c      " + " ".join(f"{c:>6d}" for c in curve["c"]))
    for alg in spec.selection.algorithms:
        print(f"{alg:14s}" + " ".join(f"{v:6.3f}" for v in curve[alg]))
    print("(mean CRLB normalised by the optimum's mean CRLB; global-crlb is the optimum)")


if __name__ == "__main__":
    main()
