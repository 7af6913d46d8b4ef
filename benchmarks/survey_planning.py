"""The survey plans the next beacons (#36): leave two transmitters out of a survey, fit the
model to what is left, ask the placement engine where two more go (the remaining ones locked)
and what they gain, and compare the gains the fitted model predicts with those measured.

For each left-out pair (drawn at random from the survey's transmitters, ``--pairs``, seed
``--seed``): the survey without the pair is split train -> test as the example is (tetam
example data: ``set_1`` -> ``set_2``); the shared path-loss fit of its training part sets the
RF model (``beaconlib.survey.fit.rf_model``) over the building's plan; then

- **measured**: the P75 of the test error of ``--method`` (default the GP fingerprint, the
  validated pick on this data) trained on the survey without the pair, and with it (the
  survey as recorded): the measured gain of putting the pair back;
- **predicted, the real pair**: the P75 of the information bound (CRLB, ``placement_bound``
  with objective ``p75``) over the plan's lattice with the remaining transmitters, and with
  the pair added back where it was: the gain the fitted model predicts for it;
- **the engine's pair**: ``placement: {kind: optimized, count: 2, objective: p75, locked:
  the remaining}``: where it puts two more and the gain it predicts for them (the engine's
  own answer cannot be measured: nobody surveyed with transmitters there).

Prints a markdown table and the rank correlation of predicted and measured gains over the
pairs; writes JSON lines to ``--out``.

    python benchmarks/survey_planning.py --pairs 8 --out /tmp/planning.jsonl"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import _common  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data" / "tetam"


def main() -> None:
    from scipy.stats import spearmanr

    from beaconlib import load_map, parse_spec
    from beaconlib.placement.information import objective_lattice, placement_bound
    from beaconlib.placement.run import optimized_design
    from beaconlib.survey.fit import fit_path_loss, rf_model
    from beaconlib.survey.gp import gp_fingerprint
    from beaconlib.survey.keep import restrict
    from beaconlib.survey.methods import knn
    from beaconlib.survey.metrics import point_errors
    from beaconlib.survey.run import load_dataset

    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--method", choices=["gp-fingerprint", "weighted-knn"], default="gp-fingerprint")
    parser.add_argument("--step", type=float, default=0.5, help="the bound's lattice, metres")
    parser.add_argument("--out", default="survey_planning.jsonl")
    args = parser.parse_args()

    survey = load_dataset(DATA)
    plan = load_map(DATA / "map.json")
    t = len(survey.transmitters)
    rng = np.random.default_rng(args.seed)
    pairs = []
    while len(pairs) < args.pairs:
        pair = tuple(sorted(rng.choice(t, 2, replace=False).tolist()))
        if pair not in pairs:
            pairs.append(pair)

    def p75(part) -> float:
        train, test = part.split(["set_1"], ["set_2"])
        if args.method == "gp-fingerprint":
            estimates = gp_fingerprint(train, test.unplaced(), seed=args.seed)[0]
        else:
            estimates = knn(train, test.unplaced(), weighted=True, seed=args.seed, validation={"by": "point"})[0]
        return float(np.percentile(point_errors(estimates, test.xy), 75))

    full_p75 = p75(survey)
    lattice = objective_lattice(plan, args.step, args.step / 2)
    points = lattice.points.numpy().astype(np.float64)
    rows = []
    for pair in pairs:
        started = time.perf_counter()
        kept = [i for i in range(t) if i not in pair]
        minus = restrict(survey, kept)
        train_minus = minus.split(["set_1"], ["set_2"])[0]
        fit = fit_path_loss(train_minus, plan, shared=True)
        rf = rf_model(fit)
        channels = t  # one channel each: BLE advertisers, no same-channel interference in this model
        kept_xy, pair_xy = survey.transmitter_xy[kept], survey.transmitter_xy[list(pair)]
        bound_minus = placement_bound(plan, rf, kept_xy, np.arange(len(kept)), channels, points, "p75")
        bound_real = placement_bound(plan, rf, np.vstack([kept_xy, pair_xy]), np.arange(t), channels, points, "p75")
        spec = parse_spec({
            "name": "plan-two-more", "map": "tetam", "channels": channels, "seed": args.seed, "preset": "quick",
            "evaluation": {"step": args.step, "offset": args.step / 2},
            "placement": {"kind": "optimized", "count": 2, "objective": "p75",
                          "locked": [{"x": float(x), "y": float(y), "channel": j} for j, (x, y) in enumerate(kept_xy)]},
        })
        design = optimized_design(spec, plan, rf=rf)
        measured_minus = p75(minus)
        row = {"left_out": [survey.transmitters[i] for i in pair], "measured_p75_without": measured_minus,
               "measured_p75_with": full_p75, "measured_gain": measured_minus - full_p75,
               "bound_p75_without": bound_minus, "bound_p75_real_pair": bound_real,
               "predicted_gain_real_pair": bound_minus - bound_real,
               "engine_pair": design.positions[len(kept):].round(2).tolist(), "engine_bound_p75": design.bound,
               "predicted_gain_engine_pair": bound_minus - design.bound, "engine_gains": design.gains,
               "fit_rms_db": fit.rms_db, "seconds": time.perf_counter() - started}
        rows.append(row)
        print(json.dumps(row), flush=True)
    with open(args.out, "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    print(f"\n{args.method}, tetam example data (set_1 -> set_2), {len(pairs)} pairs drawn with seed {args.seed}; "
          f"P75 with all {t}: {full_p75:.2f} m\n")
    print("| left out | measured P75 without → with (gain) | bound P75 without → real pair (predicted gain) "
          "| engine's pair: bound P75 (predicted gain) |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {', '.join(r['left_out'])} | {r['measured_p75_without']:.2f} → {r['measured_p75_with']:.2f} "
              f"({r['measured_gain']:+.2f}) | {r['bound_p75_without']:.2f} → {r['bound_p75_real_pair']:.2f} "
              f"({r['predicted_gain_real_pair']:+.2f}) | {r['engine_bound_p75']:.2f} "
              f"({r['predicted_gain_engine_pair']:+.2f}) |")
    rho = spearmanr([r["predicted_gain_real_pair"] for r in rows], [r["measured_gain"] for r in rows])
    better = sum(r["predicted_gain_engine_pair"] >= r["predicted_gain_real_pair"] - 1e-9 for r in rows)
    print(f"\nrank correlation of predicted and measured gains over the pairs: {rho.statistic:.2f} "
          f"(p = {rho.pvalue:.2f}); the engine's pair predicted at least the real pair's gain in {better} of "
          f"{len(rows)}")


if __name__ == "__main__":
    main()
