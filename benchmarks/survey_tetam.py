"""The survey methods on the FULL tetam BLE dataset (CC0; Daniş et al.): the path-loss fit on
``set_1`` and every method trained on ``set_1``, scored on ``set_2`` (another day) and on the
9 tracks. Prints the markdown table of docs/surveys.md, with the date and the commit.

    python benchmarks/survey_tetam.py [/path/to/ble-rssi-tetam] [--max-per-point N]

Protocol: one-second windows (``read_tetam`` defaults), every window of every set (or at most
``--max-per-point`` per surveyed point), the floor plan of the 0.2 m occupancy grid (the
survey moved to its frame, +0.1 m), the shared fit (Huber), seed 0, the methods with the
spec defaults (k on 20 % of set_1's positions held out; SVM on 4,000 windows; MLP 64-64;
ranging inverting the fit; sim-to-real with the example's training: smoke preset, 2,000
iterations, a 128-wide localizer of 3 blocks)."""

from __future__ import annotations

import argparse
import datetime
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np

import _common  # noqa: F401
from beaconlib import from_occupancy, read_occ, read_tetam
from beaconlib.experiments import run_experiment
from beaconlib.results import validate_result
from beaconlib.specs import parse_spec
from beaconlib.survey_spec import METHODS

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "datasets" / "ble-rssi-tetam"


def spec(test: list[str], max_per_point: int | None) -> dict:
    return {"kind": "survey", "name": "tetam", "map": "tetam", "seed": 0, "preset": "smoke",
            "training": {"iterations": 2000}, "inference": {"width": 128, "blocks": 3},
            "survey": {"dataset": "full tetam", "max_per_point": max_per_point, "methods": list(METHODS),
                       "split": {"by": "group", "train": ["set_1"], "test": test}}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--max-per-point", type=int, default=None)
    args = parser.parse_args()
    grid = read_occ(args.root / "occ" / "tetam_0.2.occ")
    plan = from_occupancy(grid, name="tetam")
    origin = np.array(grid.origin)
    survey = read_tetam(args.root)
    survey = replace(survey, xy=survey.xy - origin, transmitter_xy=survey.transmitter_xy - origin)
    tracks = [g for g in survey.groups if not g.startswith("set_")]
    results = {}
    for label, test in (("set_2", ["set_2"]), ("tracks", tracks)):
        result = run_experiment(parse_spec(spec(test, args.max_per_point)), plan=plan, survey=survey)
        validate_result(result)
        results[label] = result
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    fit = results["set_2"]["survey"]["fit"]
    m = results["set_2"]["metrics"]
    print(f"tetam (full), {datetime.date.today()}, commit {commit.strip()}; train set_1 "
          f"({m['train_points']} windows), test set_2 ({m['test_points']}) and the 9 tracks "
          f"({results['tracks']['metrics']['test_points']}); seed 0")
    print(f"\nfit (set_1, shared, Huber): residual RMS {fit['rms_db']:.2f} dB, robust sigma {fit['sigma_db']:.2f} dB, "
          f"{fit['readings']} readings")
    for p in fit["parameters"]:
        print(f"  {p['name']}: {p['value']:.3f} [{p['ci_low']:.3f}, {p['ci_high']:.3f}]")
    print("  per receiver RMS (dB): " + ", ".join(f"{v:.1f}" for v in fit["rms_db_per_transmitter"].values()))
    print("\n| method | set_2 mean (m) | set_2 P75 (m) | tracks mean (m) | tracks P75 (m) |")
    print("|---|---|---|---|---|")
    for method in METHODS:
        a, b = results["set_2"]["survey"]["methods"][method], results["tracks"]["survey"]["methods"][method]
        print(f"| {method} | {a['mean']:.2f} | {a['p75']:.2f} | {b['mean']:.2f} | {b['p75']:.2f} |")
    centre = survey.xy[survey.group == "set_1"].mean(0)
    guess = [np.linalg.norm(np.array(r["survey"]["test_points"]["xy"]) - centre, axis=1) for r in results.values()]
    print(f"| (guess: set_1's centre) | {guess[0].mean():.2f} | {np.percentile(guess[0], 75):.2f} | "
          f"{guess[1].mean():.2f} | {np.percentile(guess[1], 75):.2f} |")


if __name__ == "__main__":
    main()
