"""Seed 002 Fig. 3: the full study, pooled over seeds, beside the paper's three statements.

Runs ``fig3_study`` for 10,000 trials at each of the seeds 0-4 (four algorithms, c = 3..14,
14 beacons in range, the slot TDMA model unless ``--tdma cycle``), pools the 50,000 trials
and prints per c and algorithm:

- the mean CRLB over the mean optimal CRLB (the paper's normalisation: "the y-axis is
  equalized to the average optimal CRLB"; a ratio, no unit);
- the median of the per-trial ratio CRLB / optimal CRLB;
- the 95 % percentile-bootstrap interval of the mean ratio (trials resampled with
  replacement, the same resample for every algorithm).

The paper states no values for Fig. 3 (it gives only the plot), so there is no column of
paper values. The paper's three statements are checked with paired bootstrap intervals of
the differences of mean ratios (PASS: the interval lies on the stated side of 0):

1. at c = 3 local-crlb is better than global-nearest (and than local-nearest) -- global-crlb
   is the optimum by construction, so "best" means best of the three others;
2. from c = 4 on, the global methods are better than the local ones: global-nearest below
   both local algorithms for every c = 4..13 (at c = 14 all 14 beacons are selected and
   every algorithm is the optimum);
3. local-crlb is below local-nearest for every c = 3..13.

``--in-range null`` draws the deployments unconditioned (``beacons_in_range: null``: whatever
falls in range, about 14 of the 40 beacons on average); a c then pools the trials with at
least c beacons in range, and c = 14 is no longer "every beacon". Statement 2 is checked
over c = 4..9 (issue 26's reading), and c >= 10 is reported apart as a finding.

Writes the curves to docs/selection_fig3.png (``--png``; Pillow only).

    python benchmarks/selection_fig3.py [trials] [--seeds 0,1,2,3,4] [--tdma slot|cycle]
                                        [--in-range 14|null] [--c-max 14] [--resamples 2000]
                                        [--png PATH|none]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

import _common  # noqa: F401
from _common import report
from beaconlib.selection.crlb import rss_constant
from beaconlib.selection.study import (
    BOOTSTRAP_STREAM,
    CONFIDENCE,
    bootstrap_ratios,
    fig3_curve,
    fig3_study,
)
from beaconlib.specs import parse_spec

ROOT = Path(__file__).resolve().parent.parent
ALGS = ("global-crlb", "global-nearest", "local-nearest", "local-crlb")
COLOURS = {"global-crlb": (0, 0, 0), "global-nearest": (0, 130, 200), "local-nearest": (245, 130, 48),
           "local-crlb": (230, 25, 75)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("trials", nargs="?", type=int, default=10_000, help="trials per seed")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--tdma", choices=("slot", "cycle"), default="slot")
    parser.add_argument("--in-range", default="14", help="beacons in range per deployment (the paper's m_b = 14); "
                        "'null': unconditioned")
    parser.add_argument("--c-max", type=int, default=None, help="the largest c (default: 14); unconditioned, "
                        "the exhaustive optimum of a deployment with more than 16 beacons in range costs "
                        "C(n, c) subsets a size, so a smaller c_max is much faster")
    parser.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples of the pooled trials")
    parser.add_argument("--png", default=str(ROOT / "docs" / "selection_fig3.png"), help="'none': no picture")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    in_range = None if args.in_range == "null" else int(args.in_range)
    sel = parse_spec(
        {
            "kind": "beacon-selection",
            "selection": {"trials": args.trials, "tdma": args.tdma, "beacons_in_range": in_range, "c_max": args.c_max},
        }
    ).selection
    a = rss_constant(sel.path_loss_exponent, sel.sigma_db)

    started = time.perf_counter()
    per_seed, runs = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        out = fig3_study(nodes=sel.nodes, r_tx=sel.r_tx, trials=sel.trials, c_min=sel.c_min, c_max=sel.c_max,
                         algorithms=list(ALGS), a=a, seed=seed, beacons_in_range=sel.beacons_in_range,
                         tdma=sel.tdma, bootstrap=0, per_trial=True)
        runs.append(out["per_trial"])
        per_seed.append(out["curve"])
        print(f"seed {seed}: {sel.trials:,} trials in {time.perf_counter() - t0:.1f} s; "
              f"{out['mean_beacons_in_range']:.2f} beacons in range on average")
    study_seconds = time.perf_counter() - started
    cs = runs[0]["c"]
    optimum = np.concatenate([r["optimum"] for r in runs])
    values = {alg: np.concatenate([r[f"crlb_{alg}"] for r in runs]) for alg in ALGS}
    t0 = time.perf_counter()
    replicates = bootstrap_ratios(optimum, values, args.resamples, np.random.default_rng((*seeds, BOOTSTRAP_STREAM)))
    curve = fig3_curve(cs, optimum, values, replicates=replicates)
    bootstrap_seconds = time.perf_counter() - t0
    seconds = time.perf_counter() - started
    report(
        "selection_fig3",
        tdma=sel.tdma,
        beacons_in_range=str(sel.beacons_in_range),
        seeds=len(seeds),
        trials_per_seed=sel.trials,
        seconds=seconds,
        study_seconds=study_seconds,
        bootstrap_seconds=bootstrap_seconds,
    )

    print(f"\nTDMA model: {sel.tdma}; beacons in range: {sel.beacons_in_range or 'unconditioned'}; "
          f"{len(optimum):,} trials ({len(seeds)} seeds x {sel.trials:,}); "
          f"{args.resamples} bootstrap resamples. Paper: Fig. 3 is a plot only, no values in the text.")
    print("mean = mean CRLB / mean optimal CRLB (the paper's y axis, a ratio); median = median of the "
          "per-trial CRLB / optimal CRLB; CI = 95 % bootstrap interval of the mean\n")
    print(f"{'c':>3} {'algorithm':15s} {'mean':>8s} {'median':>8s} {'95 % CI':>19s}   per-seed means")
    for j, c in enumerate(curve["c"]):
        print(f"{c:3d} trials with at least c beacons in range: {curve['trials_per_c'][j]:,}")
        for alg in ALGS:
            seeds_txt = " ".join(f"{s[alg][j]:.3f}" for s in per_seed)
            print(f"{c:3d} {alg:15s} {curve[alg][j]:8.3f} {curve[f'{alg}_median'][j]:8.3f} "
                  f"[{curve[f'{alg}_ci_low'][j]:7.3f}, {curve[f'{alg}_ci_high'][j]:7.3f}]   {seeds_txt}")

    print()
    for line in statements(curve, replicates, per_seed, every_beacon=sel.beacons_in_range):
        print(line)
    if args.png != "none":
        title = (f"Seed 002, Fig. 3 ({sel.tdma} TDMA): {len(seeds)} seeds x {sel.trials:,} trials, "
                 f"m_b = {sel.beacons_in_range or 'unconditioned'}")
        draw_png(curve, Path(args.png), title)
        print(f"\nwrote {args.png}")


STATEMENT_2_LAST = 9  # statement 2 as read in issue 26: c = 4..9


def statements(curve: dict, replicates: np.ndarray, per_seed: list[dict], every_beacon: int | None = 14) -> list[str]:
    """The paper's three statements, each PASS when the paired 95 % bootstrap interval of the
    difference of mean ratios lies below 0 for every comparison it makes. ``every_beacon``:
    the c at which every beacon in range is selected (the conditioning's m_b; None:
    unconditioned, no such c)."""
    col = {c: j for j, c in enumerate(curve["c"])}
    k = {alg: i for i, alg in enumerate(ALGS)}
    tail = 100 * (1 - CONFIDENCE) / 2

    def diff(better: str, worse: str, c: int):
        j = col[c]
        d = replicates[:, k[better], j] - replicates[:, k[worse], j]
        lo, hi = np.percentile(d, [tail, 100 - tail])
        return curve[better][j] - curve[worse][j], lo, hi

    def check(pairs, label):
        rows, ok = [], True
        for better, worse, c in pairs:
            point, lo, hi = diff(better, worse, c)
            ok &= hi < 0
            j = col[c]
            verdict = "below 0" if hi < 0 else ("above 0" if lo > 0 else "includes 0")
            rows.append(f"    c={c:2d} {better} {curve[better][j]:.3f} vs {worse} {curve[worse][j]:.3f}: "
                        f"difference {point:+.3f} [{lo:+.3f}, {hi:+.3f}] ({verdict}); medians "
                        f"{curve[f'{better}_median'][j]:.3f} vs {curve[f'{worse}_median'][j]:.3f}")
        return [f"{'PASS' if ok else 'FAIL'}  {label}"] + rows

    last = max(c for c in curve["c"] if every_beacon is None or c < every_beacon)  # below "all beacons"
    out = check([("local-crlb", "global-nearest", 3), ("local-crlb", "local-nearest", 3)],
                "1. local-crlb is the best non-optimal algorithm at c = 3 (mean ratios)")
    j3 = col[3]
    wins = sum(s["local-crlb"][j3] < min(s["global-nearest"][j3], s["local-nearest"][j3]) for s in per_seed)
    out.append(f"    per seed: local-crlb best of the three at c = 3 in {wins} of {len(per_seed)} seeds")
    top = min(STATEMENT_2_LAST, last)  # issue 26: the statement read over c = 4-9, the crossover after apart
    out += check([(g, lo, c) for c in range(4, top + 1) for g, lo in
                  (("global-nearest", "local-nearest"), ("global-nearest", "local-crlb"))],
                 f"2. from c = 4 (to {top}) global-nearest (and the optimum) below both local algorithms")
    after = [c for c in range(top + 1, last + 1) if c in col]
    if after:  # the crossover: how far global-nearest's mean ratio lies above local-crlb's (+: local-crlb lower)
        lead = ", ".join(f"c={c} {100 * (curve['global-nearest'][col[c]] / curve['local-crlb'][col[c]] - 1):+.1f} %"
                         for c in after)
        out.append(f"    finding (c >= {top + 1}, outside the statement): global-nearest / local-crlb - 1 of the "
                   f"mean ratios: {lead}")
        out += check([("local-crlb", "global-nearest", c) for c in after],
                     f"   local-crlb below global-nearest for c = {top + 1}..{last}")[1:]
    out += check([("local-crlb", "local-nearest", c) for c in range(3, last + 1)],
                 f"3. local-crlb below local-nearest for every c = 3..{last}")
    return out


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType sizes
        return ImageFont.load_default()


def draw_png(curve: dict, path: Path, title: str) -> None:
    """Two panels: every c on a log y axis, and c >= 6 on a linear one. Per algorithm the
    mean ratio (solid, the 95 % interval as bars) and the median ratio (dashed)."""
    width, height = 1400, 640
    img = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(img)
    font, small = _font(16), _font(13)
    draw.text((width / 2, 22), title, fill="black", font=font, anchor="mm")
    hi = max(max(curve[f"{alg}_ci_high"]) for alg in ALGS)
    _panel(img, draw, curve, (95, 60, 610, height - 80), [c for c in curve["c"]], (0.95, max(2.0, hi * 1.1)),
           True, "all c (log scale)", font, small)
    zoom = [c for c in curve["c"] if c >= 6]
    top = max(max(v for c, v in zip(curve["c"], curve[f"{alg}_ci_high"], strict=True) if c >= 6) for alg in ALGS)
    _panel(img, draw, curve, (700, 60, 1170, height - 80), zoom, (0.99, top + 0.02), False,
           "c >= 6 (linear scale)", font, small)
    label = "mean CRLB / mean optimal CRLB (ratio, no unit)"
    box = draw.textbbox((0, 0), label, font=font)
    text = Image.new("RGBA", (box[2] + 4, box[3] + 4), (255, 255, 255, 0))
    ImageDraw.Draw(text).text((2, 2), label, fill="black", font=font)
    text = text.rotate(90, expand=True)
    img.paste(text, (12, int(height / 2 - text.height / 2)), text)
    draw.text((640, height - 25), "subset size c (beacons selected)", fill="black", font=font, anchor="mm")

    lx, ly = 1195, 70  # legend
    for n, alg in enumerate(ALGS):
        y = ly + 24 * n
        draw.line([lx, y + 8, lx + 30, y + 8], fill=COLOURS[alg], width=2)
        draw.ellipse([lx + 12, y + 5, lx + 18, y + 11], fill=COLOURS[alg])
        draw.text((lx + 38, y + 8), alg, fill="black", font=small, anchor="lm")
    y = ly + 24 * len(ALGS) + 4
    _dashed(draw, [(lx, y + 8), (lx + 30, y + 8)], (90, 90, 90))
    draw.text((lx + 38, y + 8), "median", fill="black", font=small, anchor="lm")
    notes = ["solid: mean ratio; bars:", "95 % bootstrap interval", "of the mean", "",
             "dashed: median of the", "per-trial CRLB / optimal", "CRLB", "",
             "CRLB: the Eq. 3 bound on", "the location variance", "(m^2); the ratio has no", "unit"]
    for n, line in enumerate(notes):
        draw.text((lx, y + 34 + 17 * n), line, fill=(60, 60, 60), font=small)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)


def _panel(img, draw, curve, frame, cs, yrange, log, name, font, small) -> None:
    left, top, right, bottom = frame
    x0, x1 = min(cs) - 0.3, max(cs) + 0.3
    f = math.log if log else (lambda r: r)
    y0, y1 = f(yrange[0]), f(yrange[1])

    def px(c: float) -> float:
        return left + (c - x0) / (x1 - x0) * (right - left)

    def py(r: float) -> float:
        return bottom - (f(r) - y0) / (y1 - y0) * (bottom - top)

    draw.text(((left + right) / 2, top - 14), name, fill="black", font=small, anchor="mm")
    if log:
        ticks = [r for r in (1, 1.2, 1.5, 2, 3, 4, 5, 7, 10, 15, 20, 30, 50) if yrange[0] <= r <= yrange[1]]
    else:
        step = 0.05 if yrange[1] - yrange[0] < 0.6 else 0.1
        ticks = [round(1 + step * k, 2) for k in range(int((yrange[1] - 1) / step) + 1)]
    for r in ticks:
        y = py(r)
        draw.line([left, y, right, y], fill=(225, 225, 225))
        draw.line([left - 5, y, left, y], fill="black")
        draw.text((left - 8, y), f"{r:g}", fill="black", font=small, anchor="rm")
    draw.rectangle([left, top, right, bottom], outline="black")
    for c in cs:
        draw.line([px(c), bottom, px(c), bottom + 5], fill="black")
        draw.text((px(c), bottom + 8), str(c), fill="black", font=small, anchor="mt")
    index = [curve["c"].index(c) for c in cs]
    for n, alg in enumerate(ALGS):
        colour = COLOURS[alg]
        dx = (n - 1.5) * 0.06 * (right - left) / (x1 - x0)  # spread the interval bars a little
        mean = [curve[alg][j] for j in index]
        points = [(px(c), py(r)) for c, r in zip(cs, mean, strict=True)]
        draw.line(points, fill=colour, width=2)
        for j, (x, y) in zip(index, points, strict=True):
            lo, hi_ = py(curve[f"{alg}_ci_low"][j]), py(curve[f"{alg}_ci_high"][j])
            draw.line([x + dx, lo, x + dx, hi_], fill=colour, width=1)
            draw.line([x + dx - 3, lo, x + dx + 3, lo], fill=colour)
            draw.line([x + dx - 3, hi_, x + dx + 3, hi_], fill=colour)
            draw.ellipse([x - 3, y - 3, x + 3, y + 3], fill=colour)
        _dashed(draw, [(px(c), py(curve[f"{alg}_median"][j])) for c, j in zip(cs, index, strict=True)], colour)


def _dashed(draw: ImageDraw.ImageDraw, points, colour, dash: float = 7.0) -> None:
    for (xa, ya), (xb, yb) in zip(points, points[1:], strict=False):
        length = math.hypot(xb - xa, yb - ya)
        steps = max(1, int(length // dash))
        for s in range(0, steps, 2):
            t0, t1 = s / steps, min(1.0, (s + 1) / steps)
            draw.line([xa + (xb - xa) * t0, ya + (yb - ya) * t0, xa + (xb - xa) * t1, ya + (yb - ya) * t1],
                      fill=colour, width=2)


if __name__ == "__main__":
    main()
