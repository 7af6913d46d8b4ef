"""The keep-k study on the tetam example data (``examples/survey_tetam_keep.json``: train
``set_1``, test ``set_2``, seed 0, weighted kNN scoring; CRLB-greedy, the learned selection
at 300 iterations, 20 random draws per k) drawn as ``docs/survey_keep_k.png``: the mean error
on the test points against k, one line per selector, random's mean +- one standard
deviation over its draws as a band, with the data, split, seed, date and commit in the
picture. Prints the curves as a markdown table.

    python benchmarks/survey_keep.py [--result runs/keep/result.json] [--out docs/survey_keep_k.png]

Without ``--result`` the example spec is run here (a couple of minutes on 2 cores)."""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

import _common  # noqa: F401
from beaconlib import clean, load_map, parse_spec, run_experiment

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "survey_tetam_keep.json"
COLOURS = {"crlb-greedy": (31, 119, 180), "learned": (214, 39, 40), "random": (90, 90, 90)}
SIZE, LEFT, RIGHT, TOP, BOTTOM = (760, 440), 70, 180, 56, 50
INK, GRID, BAND = (30, 30, 30), (225, 225, 225), (215, 215, 215)


def commit() -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


def run_example() -> dict:
    spec = json.loads(SPEC.read_text())
    spec["map"], spec["survey"]["dataset"] = (
        str(SPEC.parent / spec["map"]),
        str(SPEC.parent / spec["survey"]["dataset"]),
    )
    parsed = parse_spec(spec)
    return clean(run_experiment(parsed, plan=load_map(parsed.map)))


def draw(result: dict, out: Path, caption: str) -> None:
    curves = result["survey"]["keep"]["curves"]
    ks = np.array(next(iter(curves.values()))["k"], dtype=float)
    values = np.concatenate([np.asarray(c["mean_error"]) + np.asarray(c.get("spread") or 0.0) for c in curves.values()])
    lo, hi = 0.0, float(np.ceil(values.max()))
    image = Image.new("RGB", SIZE, (255, 255, 255))
    d, font = ImageDraw.Draw(image), ImageFont.load_default()
    x0, x1, y0, y1 = LEFT, SIZE[0] - RIGHT, SIZE[1] - BOTTOM, TOP

    def px(k, e):
        kx = (k - ks[0]) / max(ks[-1] - ks[0], 1)
        return x0 + kx * (x1 - x0), y0 - (e - lo) / (hi - lo) * (y0 - y1)

    for e in np.arange(lo, hi + 1e-9, 1.0):
        d.line([px(ks[0], e), px(ks[-1], e)], fill=GRID)
        d.text((x0 - 30, px(ks[0], e)[1] - 6), f"{e:g}", fill=INK, font=font)
    for k in ks:
        d.line([px(k, lo), (px(k, lo)[0], px(k, lo)[1] + 4)], fill=INK)
        d.text((px(k, lo)[0] - 4, y0 + 8), f"{k:g}", fill=INK, font=font)
    random = curves.get("random")
    if random and random.get("spread"):
        mean, spread = np.asarray(random["mean_error"]), np.asarray(random["spread"])
        band = [px(k, e) for k, e in zip(ks, mean + spread, strict=True)]
        band += [px(k, e) for k, e in zip(ks[::-1], (mean - spread)[::-1], strict=True)]
        d.polygon(band, fill=BAND)
    d.rectangle([x0, y1, x1, y0], outline=INK)
    for i, (name, curve) in enumerate(curves.items()):
        points = [px(k, e) for k, e in zip(ks, curve["mean_error"], strict=True)]
        d.line(points, fill=COLOURS.get(name, INK), width=3)
        for x, y in points:
            d.ellipse([x - 3, y - 3, x + 3, y + 3], fill=COLOURS.get(name, INK))
        ly = y1 + 10 + 18 * i
        d.line([(x1 + 14, ly + 6), (x1 + 40, ly + 6)], fill=COLOURS.get(name, INK), width=3)
        label = f"{name} (mean of {result['spec']['survey']['keep']['draws']})" if name == "random" else name
        d.text((x1 + 46, ly), label, fill=INK, font=font)
    d.rectangle([x1 + 14, y1 + 10 + 18 * len(curves), x1 + 40, y1 + 22 + 18 * len(curves)], fill=BAND)
    d.text((x1 + 46, y1 + 10 + 18 * len(curves)), "random +- 1 std", fill=INK, font=font)
    d.text((x0, 10), "Keep k of the 12 tetam receivers: mean error on set_2 (m), weighted kNN trained on set_1",
           fill=INK, font=font)
    d.text((x0, 26), caption, fill=INK, font=font)
    d.text(((x0 + x1) // 2 - 80, SIZE[1] - 22), "k: transmitters kept", fill=INK, font=font)
    d.text((8, y1 - 14), "mean error (m)", fill=INK, font=font)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out)


def table(result: dict) -> str:
    curves = result["survey"]["keep"]["curves"]
    names = list(curves)
    lines = ["| k | " + " | ".join(f"{n} mean / P75 (m)" for n in names) + " |", "|---" * (len(names) + 1) + "|"]
    for i, k in enumerate(next(iter(curves.values()))["k"]):
        cells = [f"{curves[n]['mean_error'][i]:.2f} / {curves[n]['p75_error'][i]:.2f}" for n in names]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--result", type=Path, help="a result.json of the example spec (else it is run here)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "survey_keep_k.png")
    args = parser.parse_args()
    result = json.loads(args.result.read_text()) if args.result else run_example()
    stamp = f"{datetime.date.today().isoformat()}, commit {commit()}"
    caption = f"tetam example data (examples/data/tetam), set_1 -> set_2, seed {result['spec']['seed']}; {stamp}"
    draw(result, args.out, caption)
    print(f"{args.out} ({caption})\n")
    print(table(result))
    fit = result["survey"]["fit"]
    print(f"\nfit residual RMS {fit['rms_db']:.2f} dB, robust sigma {fit['sigma_db']:.2f} dB")


if __name__ == "__main__":
    main()
