"""Seed-000 Tables I/II at the quick preset over held-out seeds: per map and method the beacons,
RMSE and Max Error as mean +- std over the seeds, beside the paper's numbers, and the ratio of
learned/learned to the best hand-crafted layout per seed. `make reproduce` runs it.

The quick preset was tuned on seeds 0-1; the default seeds 2 3 4 are held out. Each run's
result goes to ``<out>/<map>-<method>-seed<S>[-<layers>].json`` and a run whose file exists
is not run again, so an interrupted reproduction goes on where it stopped and
``--table-only`` prints the tables from the files alone.

Usage: python benchmarks/reproduce.py [--maps map1 map2] [--seeds 2 3 4] [--methods ...]
       [--layers bias-before-bn|reference] [--jobs 2] [--iterations N] [--out DIR] [--table-only]"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import _common  # noqa: F401
from _common import report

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
TARGET_RATIO, TARGET_BEACONS = 0.90, 50


def specs(map_name: str, iterations: int | None, seed: int, layers: str | None) -> dict[str, dict]:
    training = {"iterations": iterations} if iterations else {}
    inference = {"layers": layers} if layers else {}
    human = {"kind": "fixed", "layout": HUMAN[map_name]}
    return {
        "human/kNN": {"map": map_name, "seed": seed, "placement": human, "inference": {"kind": "knn"}},
        "human/learned": {"map": map_name, "seed": seed, "placement": human, "training": training,
                          "inference": inference},
        "learned/learned": {"map": map_name, "seed": seed, "training": training, "inference": inference,
                            "placement": {"kind": "learned", "regularizer": REGULARIZER[map_name]}},
    }


def run_file(out: Path, map_name: str, method: str, seed: int, layers: str | None) -> Path:
    suffix = f"-{layers}" if layers else ""
    return out / f"{map_name}-{method.replace('/', '_')}-seed{seed}{suffix}.json"


def commit() -> str:
    """The checked-out commit, with ``+dirty`` when the working tree differs from it."""
    root = Path(__file__).resolve().parent.parent
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True).stdout
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "beaconlib"], cwd=root).returncode
    return (head.strip() or "unknown") + ("+dirty" if dirty else "")


def run_one(spec: dict, path: Path, threads: int) -> None:
    """One run in this process (the child of ``--one``): its metrics, timing and placement."""
    import torch

    from beaconlib.experiments import run_experiment
    from beaconlib.specs import parse_spec

    torch.set_num_threads(threads)
    started = time.perf_counter()
    result = run_experiment(parse_spec(spec))
    wall = time.perf_counter() - started
    path.write_text(
        json.dumps(
            {
                "spec": spec,
                "metrics": result["metrics"],
                "timing": result["timing"],
                "placement": result["placement"],
                "error_map": result.get("error_map"),
                "wall_s": wall,
                "threads": threads,
                "commit": commit(),
                "date": time.strftime("%Y-%m-%d"),
            },
            default=float,
        )
    )


def run_all(todo: list[tuple[dict, Path]], jobs: int) -> None:
    """Each run in its own process, ``jobs`` at a time, the cores shared out between them."""
    threads = max(1, (os.cpu_count() or 1) // jobs)

    def child(item):
        spec, path = item
        started = time.perf_counter()
        done = subprocess.run([sys.executable, __file__, "--one", json.dumps(spec), str(path),
                               str(threads)], check=False)
        print(f"{path.name}: {'done' if done.returncode == 0 else f'FAILED rc={done.returncode}'} "
              f"in {time.perf_counter() - started:.0f} s", flush=True)

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(child, todo))


def mean_std(values: list[float], fmt: str) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(statistics.mean(values), fmt)} ± {format(statistics.stdev(values), fmt)}"


def load_runs(out: Path, maps: list[str], methods: list[str], seeds: list[int], layers: str | None) -> dict:
    """The saved runs, keyed (map, method, seed); a run without its file is left out."""
    loaded = {}
    for map_name in maps:
        for method in methods:
            for seed in seeds:
                path = run_file(out, map_name, method, seed, layers)
                if path.exists():
                    loaded[map_name, method, seed] = json.loads(path.read_text())
    return loaded


def tables(out: Path, maps: list[str], seeds: list[int], methods: list[str], layers: str | None,
           markdown: bool = False) -> None:
    loaded = load_runs(out, maps, methods, seeds, layers)
    commits = sorted({r["commit"] for r in loaded.values()})
    dates = sorted({r["date"] for r in loaded.values()})
    print(f"\nPreset: quick (training and evaluation; localizer layers: {layers or 'the preset'}). "
          f"Evaluation protocol: quick (100 x 70 grid, step 0.01, 20 draws; Max Error over one block of 20). "
          f"Seeds: {' '.join(map(str, seeds))} (the preset was tuned on seeds 0-1). "
          f"Runs dated {', '.join(dates) or '-'}, commit {', '.join(commits) or '-'}.")
    print("\nmap   placement/inference  seeds  beacons        RMSE               Max Error          | "
          "paper: beacons  RMSE    MaxErr | wall min")
    for map_name in maps:
        for method in methods:
            runs = [loaded[k] for k in sorted(loaded) if k[:2] == (map_name, method)]
            if not runs:
                continue
            paper = PAPER[map_name][method]
            print(f"{map_name} {method:20s}  {len(runs):5d}  "
                  f"{mean_std([r['metrics']['num_beacons'] for r in runs], '.1f'):13s}  "
                  f"{mean_std([r['metrics']['rmse'] for r in runs], '.4f'):17s}  "
                  f"{mean_std([r['metrics']['max_error'] for r in runs], '.4f'):17s}  |  "
                  f"{paper[0]:5d}  {paper[1]:.4f}  {paper[2]:.4f} | "
                  f"{mean_std([r['wall_s'] / 60 for r in runs], '.1f')}")
    if markdown:
        print("\n| map | placement / inference | seeds | beacons | RMSE | Max Error | paper: beacons, RMSE / Max Error "
              "| wall per run |\n|---|---|---|---|---|---|---|---|")
        for map_name in maps:
            for method in methods:
                keys = [k for k in sorted(loaded) if k[:2] == (map_name, method)]
                if keys:
                    runs, paper = [loaded[k] for k in keys], PAPER[map_name][method]
                    print(f"| {map_name} | {method} | {', '.join(str(k[2]) for k in keys)} | "
                          f"{mean_std([r['metrics']['num_beacons'] for r in runs], '.1f')} | "
                          f"{mean_std([r['metrics']['rmse'] for r in runs], '.4f')} | "
                          f"{mean_std([r['metrics']['max_error'] for r in runs], '.4f')} | "
                          f"{paper[0]}, {paper[1]:.4f} / {paper[2]:.4f} | "
                          f"{mean_std([r['wall_s'] / 60 for r in runs], '.1f')} min |")
    for map_name in maps:
        ratios, beacons = [], []
        for seed in seeds:
            learned, human = (
                loaded.get((map_name, "learned/learned", seed)),
                loaded.get((map_name, "human/learned", seed)),
            )
            if learned and human:
                ratios.append(learned["metrics"]["rmse"] / human["metrics"]["rmse"])
                beacons.append(learned["metrics"]["num_beacons"])
                print(f"{map_name} seed {seed}: learned/learned RMSE = {ratios[-1]:.3f} x {HUMAN[map_name]}/learned "
                      f"with {beacons[-1]} beacons")
        if ratios:
            met = statistics.mean(ratios) <= TARGET_RATIO and max(beacons) <= TARGET_BEACONS
            print(f"{map_name}: mean ratio {mean_std(ratios, '.3f')} over {len(ratios)} seeds, "
                  f"at most {max(beacons)} beacons; target mean <= {TARGET_RATIO} with <= {TARGET_BEACONS} "
                  f"beacons: {'MET' if met else 'NOT MET'}")
            report(f"reproduce_{map_name}_ratio", mean_ratio=statistics.mean(ratios), max_beacons=max(beacons),
                   seeds=len(ratios))


def main():
    if len(sys.argv) == 5 and sys.argv[1] == "--one":
        run_one(json.loads(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4]))
        return
    parser = argparse.ArgumentParser()
    parser.add_argument("--maps", nargs="+", default=["map1", "map2"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[2, 3, 4])
    parser.add_argument("--iterations", type=int, default=None, help="override the quick preset's iterations")
    parser.add_argument("--layers", choices=["bias-before-bn", "reference"], default=None,
                        help="the localizer's layers (default: the quick preset's)")
    parser.add_argument("--methods", nargs="+", default=list(PAPER["map1"]), choices=list(PAPER["map1"]))
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time, each in its own process")
    parser.add_argument("--out", type=Path, default=Path("runs/reproduce"))
    parser.add_argument("--table-only", action="store_true", help="print the tables from the saved runs")
    parser.add_argument("--markdown", action="store_true", help="also print the table as Markdown")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.table_only:
        todo = []
        for seed in args.seeds:
            for map_name in args.maps:
                for method, spec in specs(map_name, args.iterations, seed, args.layers).items():
                    path = run_file(args.out, map_name, method, seed, args.layers)
                    if method in args.methods and not path.exists():
                        todo.append((spec, path))
        # the long runs first, so the short kNN runs fill the gaps at the end
        todo.sort(key=lambda item: "knn" in json.dumps(item[0]))
        run_all(todo, args.jobs)
    tables(args.out, args.maps, args.seeds, args.methods, args.layers, args.markdown)


if __name__ == "__main__":
    main()
