"""Seed-000 Tables I/II at the quick preset: placement, inference, channels, beacons, RMSE,
Max Error beside the paper's numbers, plus wall time. `make reproduce` runs it.

Usage: python benchmarks/reproduce.py [--maps map1 map2] [--methods ...] [--iterations N] [--out DIR]"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import _common  # noqa: F401
from _common import report
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec

PAPER = {  # (placement, inference) -> (beacons, mean error, max error)
    "map1": {"human/kNN": (544, 0.0801, 0.1756), "human/learned": (544, 0.0731, 0.1550),
             "learned/learned": (25, 0.0510, 0.1180)},
    "map2": {"human/kNN": (180, 0.0778, 0.1883), "human/learned": (180, 0.0659, 0.1568),
             "learned/learned": (21, 0.0512, 0.1118)},
}
HUMAN = {"map1": "nbp:beacon9", "map2": "nbp:beacon14"}
# Per-map regulariser (the paper: eta 0.25 on map1, 0.5 on map2). At the quick budget the
# paper's map2 value keeps too few beacons, so both use 0.25, with the quick preset's
# decay_fraction (docs/reproduction.md, how the quick preset was chosen).
REGULARIZER = {"map1": {"eta": 0.25}, "map2": {"eta": 0.25}}


def specs(map_name: str, iterations: int | None, seed: int) -> dict[str, dict]:
    training = {"iterations": iterations} if iterations else {}
    human = {"kind": "fixed", "layout": HUMAN[map_name]}
    return {
        "human/kNN": {"map": map_name, "seed": seed, "placement": human, "inference": {"kind": "knn"}},
        "human/learned": {"map": map_name, "seed": seed, "placement": human, "training": training},
        "learned/learned": {"map": map_name, "seed": seed, "training": training,
                            "placement": {"kind": "learned", "regularizer": REGULARIZER[map_name]}},
    }


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--maps", nargs="+", default=["map1", "map2"])
    parser.add_argument("--iterations", type=int, default=None, help="override the quick preset's iterations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=list(PAPER["map1"]), choices=list(PAPER["map1"]))
    parser.add_argument("--out", type=Path, default=Path("runs/reproduce"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for map_name in args.maps:
        for method, spec in specs(map_name, args.iterations, args.seed).items():
            if method not in args.methods:
                continue
            started = time.perf_counter()
            result = run_experiment(parse_spec(spec))
            wall = time.perf_counter() - started
            m = result["metrics"]
            (args.out / f"{map_name}-{method.replace('/', '_')}.json").write_text(json.dumps(
                {"metrics": m, "timing": result["timing"], "placement": result["placement"]}, default=float))
            paper = PAPER[map_name][method]
            rows.append((map_name, method, m["num_beacons"], m["rmse"], m["max_error"], paper, wall))
            report(f"reproduce_{map_name}_{method}", beacons=m["num_beacons"], rmse=m["rmse"],
                   max_error=m["max_error"], paper_rmse=paper[1], wall_s=wall)
    print("\nmap   placement/inference  ch  beacons   RMSE    MaxErr | paper: beacons  RMSE    MaxErr | wall s")
    for map_name, method, nb, rmse, mx, paper, wall in rows:
        print(f"{map_name} {method:20s}  8  {nb:7d}  {rmse:.4f}  {mx:.4f} |        {paper[0]:5d}  {paper[1]:.4f}  "
              f"{paper[2]:.4f} | {wall:6.0f}")
    for map_name in args.maps:
        by = {r[1]: r for r in rows if r[0] == map_name}
        if "learned/learned" in by and "human/learned" in by:
            ratio = by["learned/learned"][3] / by["human/learned"][3]
            print(f"{map_name}: learned/learned RMSE = {ratio:.3f} x human/learned "
                  f"(target <= 0.95 with <= 60 beacons: {by['learned/learned'][2]} beacons)")


if __name__ == "__main__":
    main()
