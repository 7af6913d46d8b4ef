"""The placement engine (#35): how fast it places, and how its layouts localize against the
fixed patterns of the same count.

Speed: the engine alone (one thread) for K = 8 and 25 on map 1 (targets 10 s and 60 s).
Accuracy: at K = 8, 16, 25 on 8 channels, on map 1, map 2 and generated office plans
(``beaconlib.sim.plans``, never used for tuning), each layout (optimized, grid, perimeter,
random) scored by the kNN localizer under the quick preset's settings with
``--draws`` evaluation draws a point; seeds held out from tuning (the ambiguity term was
designed on map 1, seed 0, K = 16). Each row: RMSE and P75 (map units), the bound the
layout predicts (``crlb_bound``), chance (always answering the centre), and the optimized
layout's RMSE over the best fixed one's. Results as JSON lines to ``--out``, resumable
(rows already there are skipped), and a table at the end.

    python benchmarks/placement.py --speed
    python benchmarks/placement.py --maps map1 map2 office:7 --counts 8 16 25 --seeds 1 2 --out placement.jsonl"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import _common  # noqa: F401
from _common import report

LAYOUTS = ("optimized", "grid", "perimeter", "random")


def plan_of(name: str):
    from beaconlib import load_map
    from beaconlib.sim.plans import office_plan

    return office_plan(int(name.split(":")[1])) if name.startswith("office:") else load_map(name)


def spec_of(name: str, layout: str, count: int, seed: int, draws: int, failures: int, inference: str = "knn",
            iterations: int | None = None):
    from beaconlib import parse_spec

    if layout in ("cold", "warm"):  # the learned placement with an exact budget, from random or optimized logits
        placement = {"kind": "learned", "budget": count, "init": "optimized" if layout == "warm" else "random"}
    elif layout == "optimized":
        placement = {"kind": "optimized", "count": count}
    else:
        placement = {"kind": "fixed", "layout": layout, "count": count}
    data = {"name": f"{layout}-{count}", "map": name.replace(":", "-"), "channels": 8, "seed": seed, "preset": "quick",
            "placement": placement, "inference": {"kind": inference},
            "evaluation": {"draws": draws, "block": draws, "failure_draws": failures}}
    if iterations:
        data["training"] = {"iterations": iterations}
    return parse_spec(data)


def speed() -> None:
    import numpy as np
    import torch

    from beaconlib.placement.information import objective_lattice
    from beaconlib.placement.optimize import optimize
    from beaconlib.sim.propagation import RFModel

    torch.set_num_threads(1)
    plan = plan_of("map1")
    lattice = objective_lattice(plan, 0.01, 0.005)
    points = lattice.points.numpy().astype(np.float64)
    for count, target in ((8, 10.0), (25, 60.0)):
        design = optimize(plan, RFModel(), 8, points, lattice.counts.numpy(), count=count)
        report("placement_speed", map="map1", beacons=count, seconds=design.seconds, target_s=target,
               ratio=design.seconds / target, evaluations=design.evaluations,
               load=f"{os.getloadavg()[0]:.2f}")


def accuracy(opts) -> None:
    import torch

    from beaconlib import run_experiment

    torch.set_num_threads(opts.threads)
    out = Path(opts.out)
    done = set()
    if out.exists():
        done = {(r["map"], r["layout"], r["count"], r["seed"]) for r in map(json.loads, out.read_text().splitlines())}
    layouts = opts.layouts or (("cold", "warm") if opts.inference == "warm" else LAYOUTS)
    inference = "learned" if opts.inference == "warm" else opts.inference
    for name in opts.maps:
        plan = plan_of(name)
        for count in opts.counts:
            for seed in opts.seeds:
                for layout, iterations in [(lay, it) for lay in layouts for it in opts.iterations or [None]]:
                    tag = layout if iterations is None else f"{layout}@{iterations}"
                    if (name, tag, count, seed) in done:
                        continue
                    spec = spec_of(name, layout, count, seed, opts.draws, opts.failure_draws, inference, iterations)
                    started = time.perf_counter()
                    doc = run_experiment(spec, plan=plan)
                    m = doc["metrics"]
                    row = {"map": name, "layout": tag, "count": count, "seed": seed, "rmse": m["rmse"],
                           "inference": inference, "iterations": m.get("iterations"),
                           "p75_error": m["p75_error"], "crlb_bound": m["crlb_bound"], "chance_rmse": m["chance_rmse"],
                           "beacons": m["num_beacons"], "failure_worst_rmse": m.get("failure_worst_rmse"),
                           "failure_worst_bound": m.get("failure_worst_bound"),
                           "optimize_seconds": doc["timing"].get("optimize_seconds"),
                           "seconds": time.perf_counter() - started, "load": os.getloadavg()[0]}
                    with out.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                    print(json.dumps(row), flush=True)
    table(out)


def table(path: Path) -> None:
    import numpy as np

    rows = [json.loads(line) for line in path.read_text().splitlines()]
    keys = sorted({(r["map"], r["count"]) for r in rows}, key=lambda k: (k[0], k[1]))
    print("\n| map | K | layout | RMSE (mean ± std) | P75 | bound | chance | optimized / best fixed (RMSE) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, count in keys:
        group = [r for r in rows if (r["map"], r["count"]) == (name, count)]
        seeds = sorted({r["seed"] for r in group})
        ratios = []
        for seed in seeds:
            by = {r["layout"].split("@")[0]: r for r in group if r["seed"] == seed}
            if "optimized" in by and all(k in by for k in LAYOUTS[1:]):
                ratios.append(by["optimized"]["rmse"] / min(by[k]["rmse"] for k in LAYOUTS[1:]))
        for layout in sorted({r["layout"] for r in group}, key=lambda x: (x not in LAYOUTS, x)):
            rs = [r for r in group if r["layout"] == layout]
            if not rs:
                continue
            rmse = np.array([r["rmse"] for r in rs])
            ratio = f"{np.mean(ratios):.2f} ± {np.std(ratios):.2f}" if layout.startswith("optimized") and ratios else ""
            print(f"| {name} | {count} | {layout} | {rmse.mean():.4f} ± {rmse.std():.4f} | "
                  f"{np.mean([r['p75_error'] for r in rs]):.4f} | {np.mean([r['crlb_bound'] for r in rs]):.4f} | "
                  f"{rs[0]['chance_rmse']:.3f} | {ratio} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--speed", action="store_true", help="the engine's speed only")
    parser.add_argument("--maps", nargs="+", default=["map1", "map2", "office:7"])
    parser.add_argument("--counts", type=int, nargs="+", default=[8, 16, 25])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--draws", type=int, default=4)
    parser.add_argument("--failure-draws", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--inference", choices=["knn", "learned", "warm"], default="knn",
                        help="the localizer scoring each layout; warm: cold against warm-started learned placement")
    parser.add_argument("--layouts", nargs="+", help="default: optimized and the fixed patterns (warm: cold, warm)")
    parser.add_argument("--iterations", type=int, nargs="+", help="training iterations (learned), each a row")
    parser.add_argument("--out", default="placement.jsonl")
    parser.add_argument("--table", action="store_true", help="print the table of --out and stop")
    opts = parser.parse_args()
    if opts.speed:
        speed()
    elif opts.table:
        table(Path(opts.out))
    else:
        accuracy(opts)


if __name__ == "__main__":
    main()
