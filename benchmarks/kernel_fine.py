"""Seed 003 fine-grained localization (Sec. 5.2, Fig. 7): the time of one n = 100 run (400
unknowns, 100 discs; target < 2 s), then the mean error at n = 25 and n = 64 beside the
paper's 0.4672 and 0.3877 (Fig. 7), for the set-up as the paper states it and for the
variants that move the figure.

Protocol: for each setting and n, the disc grid (k per side, radius R) is tuned on seeds
0-1 (k in 10, 15, 20; R in 1.25 ... 3), and the figure is the mean +- std over seeds 2-4 of
the run's mean error (all 400 unknown sensors; a sensor no disc claims gets the centre of
the disc with the largest decision value). ``claimed`` is the mean over the sensors some
disc claims, ``unclaimed`` the mean number of sensors no disc claims; ``edge`` / ``interior``
the mean error of the sensors within 1 unit of the field's border (36 % of them) and of the
others (``beaconlib.network.run.edge_split``).

``--noise-free`` gives the floor of the set-up as read: tau = 0 and the exact grid (no
perturbation), so the run draws nothing and every seed gives the same network; the best
mean error over the tuning grid of k and R, per tier. No noise-free network of the text's
set-up reaches Fig. 7's 0.4672 (tests/beaconlib/network/test_run.py asserts it for the
second tier).

    python benchmarks/kernel_fine.py              # everything (about 10 minutes on 2 cores)
    python benchmarks/kernel_fine.py --rows 0 3   # some settings only
    python benchmarks/kernel_fine.py --n 25       # the n = 25 column only
    python benchmarks/kernel_fine.py --spread     # the paper as read at n = 25 over seeds 0-29
    python benchmarks/kernel_fine.py --noise-free # the set-up as read without noise: its floor
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import _common  # noqa: F401
from _common import report
from beaconlib.experiments import run_experiment
from beaconlib.network.kernels import signal_matrix
from beaconlib.network.sensors import base_positions, unit_grid
from beaconlib.specs import parse_spec

PAPER = {25: 0.4672, 64: 0.3877}  # Fig. 7
TUNE_SEEDS, TEST_SEEDS = (0, 1), (2, 3, 4)
K_GRID, R_GRID = (10, 15, 20), (1.25, 1.5, 2.0, 2.5, 3.0)
EXACT = {"base_noise": 0.0}
EDGES = {"base_noise": 0.0, "base_grid": "field-edges"}
NOISE_FREE = {"tau": 0.0, "base_noise": 0.0}  # nothing drawn: every seed gives the same network

# (label, network overrides); the paper as read: sigma 2, tau 0.2, C 10, base grid perturbed
# by N(0, L/(2 sqrt n)), discs over the base sensors' bounding box, no intercept, smallest delta
SETTINGS = [
    ("paper as read, second tier", {"kernel": "second-tier"}),
    ("paper as read, third tier", {"kernel": "third-tier"}),
    ("paper as read, first tier (smallest delta)", {"kernel": "first-tier"}),
    ("first tier, delta of the whole (m+n)^2 matrix", {"kernel": "first-tier", "delta": "whole"}),
    ("first tier, delta = 1 (the old default, without its spectrum clipping)", {"kernel": "first-tier", "delta": 1.0}),
    ("third tier, unclaimed sensors to the grid centre", {"kernel": "third-tier", "unclaimed": "grid-centre"}),
    ("second tier + intercept (SVC)", {"kernel": "second-tier", "intercept": True}),
    ("second tier, sigma 4", {"kernel": "second-tier", "sigma": 4.0}),
    ("second tier, discs over the field", {"kernel": "second-tier", "disc_area": "field"}),
    (
        "second tier, perturbed grid edge to edge, sigma 4",
        {"kernel": "second-tier", "base_grid": "field-edges", "sigma": 4.0},
    ),
    ("second tier, exact grid (cell centres)", {"kernel": "second-tier", **EXACT}),
    ("second tier, exact grid, discs over the field", {"kernel": "second-tier", **EXACT, "disc_area": "field"}),
    ("second tier, exact grid edge to edge", {"kernel": "second-tier", **EDGES}),
    ("second tier, exact grid edge to edge, sigma 4", {"kernel": "second-tier", **EDGES, "sigma": 4.0}),
    ("third tier, exact grid edge to edge, sigma 4", {"kernel": "third-tier", **EDGES, "sigma": 4.0}),
]


def _whole_matrix_delta(seed: int, network: dict) -> float:
    """The paper's bound: -lambda_min of (S + S^T)/2 over all m + n sensors (the same draw
    as the run's: base positions, then the signal noise, from the seed's generator)."""
    rng = np.random.default_rng(seed)
    spec = parse_spec({"kind": "network-localization", "network": {**network, "delta": None}}).network
    base = base_positions("fine", spec.base_sensors, spec.field_size, rng, spec.base_noise, spec.base_grid)
    S = signal_matrix(np.vstack([base, unit_grid(spec.unknown_per_side, spec.field_size)]), spec.signal,
                      spec.sigma, spec.tau, rng)
    return max(0.0, -float(np.linalg.eigvalsh((S + S.T) / 2)[0]))


def _run(seed: int, network: dict) -> dict:
    network = {"intercept": False, **network}  # the paper as read: no intercept (the spec's default has one)
    if network.get("delta") == "whole":
        network["delta"] = _whole_matrix_delta(seed, network)
    return run_experiment(parse_spec({"kind": "network-localization", "seed": seed, "network": network}))["metrics"]


def evaluate(n: int, overrides: dict) -> dict:
    base = {"base_sensors": n, **overrides}
    tuned = min((float(np.mean([_run(s, {**base, "discs_per_side": k, "radius": R})["mean_error"]
                                 for s in TUNE_SEEDS])), k, R) for k in K_GRID for R in R_GRID)
    _, k, R = tuned
    runs = [_run(s, {**base, "discs_per_side": k, "radius": R}) for s in TEST_SEEDS]
    errors = np.array([m["mean_error"] for m in runs])
    claimed = [m["mean_error_claimed"] for m in runs if m["mean_error_claimed"] is not None]
    split = {key: np.array([m[f"mean_error_{key}"] for m in runs]) for key in ("edge", "interior")}
    return {"mean": float(errors.mean()), "std": float(errors.std()), "k": k, "R": R,
            "claimed": float(np.mean(claimed)) if claimed else float("nan"),
            "unclaimed": float(np.mean([m["unclaimed"] for m in runs])),
            "edge_fraction": runs[0]["edge_fraction"],
            **{key: float(v.mean()) for key, v in split.items()},
            **{f"{key}_std": float(v.std()) for key, v in split.items()}}


def noise_free_floor(n: int, kernel: str) -> dict:
    """The best mean error over the tuning grid of the set-up as read with tau = 0 and the
    exact grid (seed 0; nothing is drawn, so every seed gives this network)."""
    runs = {(k, R): _run(0, {"base_sensors": n, "kernel": kernel, **NOISE_FREE, "discs_per_side": k, "radius": R})
            for k in K_GRID for R in R_GRID}
    (k, R), m = min(runs.items(), key=lambda item: item[1]["mean_error"])
    return {"mean_error": m["mean_error"], "k": k, "R": R, "edge": m["mean_error_edge"],
            "interior": m["mean_error_interior"], "unclaimed": m["unclaimed"]}


def noise_free(ns) -> None:
    for n in ns:
        for kernel in ("second-tier", "third-tier", "first-tier"):
            f = noise_free_floor(n, kernel)
            report(f"kernel_fine_noise_free_n{n}", kernel=kernel, best_mean_error=f["mean_error"], k=f["k"],
                   R=f["R"], edge=f["edge"], interior=f["interior"], unclaimed=f["unclaimed"], paper=PAPER[n],
                   reaches_paper=f["mean_error"] <= PAPER[n])


def spread(seeds: int = 30) -> None:
    """The paper as read (second tier, k = 10, R = 2.5, the tuned values) at n = 25, sigma 2
    and 4, over many networks: how often a network comes out at Fig. 7's 0.4672 or below."""
    for sigma in (2.0, 4.0):
        errors = np.array([_run(s, {"base_sensors": 25, "kernel": "second-tier", "sigma": sigma,
                                    "discs_per_side": 10, "radius": 2.5})["mean_error"] for s in range(seeds)])
        report(f"kernel_fine_spread_sigma{sigma:g}", seeds=seeds, mean_error=float(errors.mean()),
               std=float(errors.std()), min=float(errors.min()), at_or_below_paper=int((errors <= PAPER[25]).sum()))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, nargs="*", help="indices into SETTINGS (default: all)")
    parser.add_argument("--n", type=int, nargs="*", choices=sorted(PAPER), default=sorted(PAPER),
                        help="the columns (base sensors) to run (default: 25 64)")
    parser.add_argument("--spread", action="store_true", help="only: is Fig. 7's n = 25 figure a lucky draw?")
    parser.add_argument("--noise-free", action="store_true", help="only: the floor of the set-up as read, tau = 0, "
                        "exact grid")
    args = parser.parse_args()
    if args.spread:
        spread()
        return
    if args.noise_free:
        noise_free(args.n)
        return
    spec = parse_spec({"kind": "network-localization", "network": {"base_sensors": 100, "discs_per_side": 10}})
    started = time.perf_counter()
    run_experiment(spec)
    seconds = time.perf_counter() - started
    report("kernel_fine_n100", unknowns=400, discs=100, seconds=seconds, target_seconds=2.0,
           ratio_to_target=seconds / 2.0)
    rows = args.rows if args.rows else range(len(SETTINGS))
    table = []
    for i in rows:
        label, overrides = SETTINGS[i]
        cells = {n: evaluate(n, overrides) for n in args.n}
        table.append((label, cells))
        for n, c in cells.items():
            report(f"kernel_fine_{i}_n{n}", setting=label.replace(" ", "_"), mean_error=c["mean"], std=c["std"],
                   claimed=c["claimed"], unclaimed=c["unclaimed"], edge=c["edge"], interior=c["interior"],
                   edge_fraction=c["edge_fraction"], k=c["k"], R=c["R"], paper=PAPER[n],
                   ratio_to_paper=c["mean"] / PAPER[n])

    def cell(x):
        extra = f" (claimed {x['claimed']:.3f}, {x['unclaimed']:.0f} unclaimed)" if x["unclaimed"] >= 10 else ""
        return f"{x['mean']:.3f} ± {x['std']:.3f}{extra}"

    def split(x):
        return f"{x['edge']:.3f} ± {x['edge_std']:.3f} / {x['interior']:.3f} ± {x['interior_std']:.3f}"

    heads = " | ".join(f"n = {n} | edge / interior, n = {n}" for n in args.n)
    print(f"\n| setting | {heads} | k, R (n = {' / '.join(map(str, args.n))}) |\n"
          f"|{'---|' * (2 * len(args.n) + 2)}\n"
          f"| paper, Fig. 7 | {' | '.join(f'{PAPER[n]} | -' for n in args.n)} | - |")
    for label, c in table:
        cols = " | ".join(f"{cell(c[n])} | {split(c[n])}" for n in args.n)
        tuned = " / ".join(f"{c[n]['k']}, {c[n]['R']:g}" for n in args.n)
        print(f"| {label} | {cols} | {tuned} |")

if __name__ == "__main__":
    main()
