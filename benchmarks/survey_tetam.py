"""The survey methods on the FULL tetam BLE dataset (CC0; Daniş et al.): the path-loss fit on
``set_1`` and every method trained on ``set_1``, scored on ``set_2`` (another day) and on the
9 tracks. Prints the markdown table of docs/surveys.md, with the date and the commit.

    python benchmarks/survey_tetam.py [/path/to/ble-rssi-tetam] [--max-per-point N]

Protocol: one-second windows (``read_tetam`` defaults), every window of every set (or at most
``--max-per-point`` per surveyed point), the floor plan of the 0.2 m occupancy grid (the
survey moved to its frame, +0.1 m), the shared fit (Huber), seed 0, the methods with the
spec defaults (before issue 26: k on 20 % of set_1's positions held out; SVM on 4,000 windows; MLP 64-64;
ranging inverting the fit; sim-to-real with the example's training: smoke preset, 2,000
iterations, a 128-wide localizer of 3 blocks). Since issue 26: k by 5-fold cross-validation
with whole spatial blocks (a quarter of set_1's extent) out, sim-to-real framed on set_1 and
not the test points; one run trains each method once and scores set_2 and the tracks (its
test points), each part's errors summarised apart. The table before those fixes (commit
cbedb83, 2026-12-13, the same protocol otherwise) is printed beside as ``BEFORE``.

Long (an hour or more on two busy cores): run it in the background, ``nice``,
``OMP_NUM_THREADS=1``, with ``--out FILE`` to keep the result document."""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np

import _common  # noqa: F401
from beaconlib import from_occupancy, read_occ, read_tetam
from beaconlib.experiments import run_experiment
from beaconlib.results import validate_result
from beaconlib.specs import parse_spec
from beaconlib.survey.fit import survey_box
from beaconlib.survey.metrics import summary
from beaconlib.survey_spec import METHODS

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "datasets" / "ble-rssi-tetam"
# docs/surveys.md before issue 26 (commit cbedb83): (set_2 mean, P75, tracks mean, P75), metres
BEFORE = {"knn": (3.89, 4.72, 3.14, 4.13), "weighted-knn": (3.88, 4.70, 3.14, 4.12),
          "kernel-svm": (3.81, 4.42, 3.19, 3.98), "ranging": (4.91, 5.70, 2.71, 3.48),
          "mlp": (3.53, 4.35, 2.78, 3.60), "sim-to-real": (4.43, 4.73, 3.24, 4.27)}


def spec(test: list[str], max_per_point: int | None, iterations: int = 2000, methods=METHODS) -> dict:
    return {"kind": "survey", "name": "tetam", "map": "tetam", "seed": 0, "preset": "smoke",
            "training": {"iterations": iterations}, "inference": {"width": 128, "blocks": 3},
            "survey": {"dataset": "full tetam", "max_per_point": max_per_point, "methods": list(methods),
                       "split": {"by": "group", "train": ["set_1"], "test": test}}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--max-per-point", type=int, default=None)
    parser.add_argument("--iterations", type=int, default=2000, help="sim-to-real's (a smoke run: fewer)")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS),
                        help="run only these (the table's other rows are left out)")
    parser.add_argument("--out", type=Path, default=None, help="write the result document here")
    args = parser.parse_args()
    grid = read_occ(args.root / "occ" / "tetam_0.2.occ")
    plan = from_occupancy(grid, name="tetam")
    origin = np.array(grid.origin)
    survey = read_tetam(args.root)
    survey = replace(survey, xy=survey.xy - origin, transmitter_xy=survey.transmitter_xy - origin)
    tracks = [g for g in survey.groups if not g.startswith("set_")]
    result = run_experiment(
        parse_spec(spec(["set_2", *tracks], args.max_per_point, args.iterations, args.methods)),
        plan=plan,
        survey=survey,
    )
    validate_result(result)
    if args.out is not None:
        args.out.write_text(json.dumps(result))
    points = result["survey"]["test_points"]
    group = np.array(points["group"], dtype=object)
    parts = {"set_2": group == "set_2", "tracks": group != "set_2"}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    fit = result["survey"]["fit"]
    m = result["metrics"]
    print(f"tetam (full), {datetime.date.today()}, commit {commit.strip()}; train set_1 "
          f"({m['train_points']} windows), test set_2 ({int(parts['set_2'].sum())}) and the 9 tracks "
          f"({int(parts['tracks'].sum())}); seed 0")
    print(f"\nfit (set_1, shared, Huber): residual RMS {fit['rms_db']:.2f} dB, robust sigma {fit['sigma_db']:.2f} dB, "
          f"{fit['readings']} readings")
    for p in fit["parameters"]:
        told = f"{p['value']:.3f} [{p['ci_low']:.3f}, {p['ci_high']:.3f}]" if p["identifiable"] else "not identifiable"
        print(f"  {p['name']}: {told}")
    print("  per receiver RMS (dB): " + ", ".join("-" if v is None else f"{v:.1f}"
                                                for v in fit["rms_db_per_transmitter"].values()))
    train = survey.subset(survey.group == "set_1")
    lo, hi = survey_box(train, plan)
    print(f"  training area (ranging's bounds, sim-to-real's frame): [{lo[0]:.2f}, {hi[0]:.2f}] x [{lo[1]:.2f}, "
          f"{hi[1]:.2f}] m; the plan (their area before issue 26): [0, {plan.width:.2f}] x [0, {plan.height:.2f}]")
    for warning in result["survey"]["warnings"]:
        print(f"  warning: {warning}")
    for name, curve in result["survey"]["validation"].items():
        print(f"  {name}: k = {curve['chosen']} by {curve['folds']}-fold CV over {curve['groups']} {curve['by']}s"
              f" ({curve['block_m'] or 0:.2f} m); {curve['score']} per k: "
              + ", ".join(f"{k}: {e:.2f}" for k, e in zip(curve["values"], curve["scores"], strict=True)))
    print("\n| method | set_2 mean (m) | set_2 P75 (m) | tracks mean (m) | tracks P75 (m) | before (cbedb83): "
          "set_2 mean / P75, tracks mean / P75 |")
    print("|---|---|---|---|---|---|")
    for method in args.methods:
        errors = np.array(points["errors"][method])
        a, b = summary(errors[parts["set_2"]]), summary(errors[parts["tracks"]])
        before = " / ".join(f"{v:.2f}" for v in BEFORE[method])
        print(f"| {method} | {a['mean']:.2f} | {a['p75']:.2f} | {b['mean']:.2f} | {b['p75']:.2f} | {before} |")
    centre = survey.xy[survey.group == "set_1"].mean(0)
    guess = np.linalg.norm(np.array(points["xy"]) - centre, axis=1)
    g2, gt = guess[parts["set_2"]], guess[parts["tracks"]]
    print(f"| (guess: set_1's centre) | {g2.mean():.2f} | {np.percentile(g2, 75):.2f} | "
          f"{gt.mean():.2f} | {np.percentile(gt, 75):.2f} | 8.51 / 11.05 / 5.04 / 6.53 |")


if __name__ == "__main__":
    main()
