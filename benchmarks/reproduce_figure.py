"""The seed-000 reproduction as a picture: per map, each method's RMSE per seed (dots), its
mean +- std over the seeds (bar and whiskers) and the paper's figure (diamond), with the
beacon counts under the methods. Reads the run files ``benchmarks/reproduce.py`` writes.

Usage: python benchmarks/reproduce_figure.py [--out-dir runs/reproduce] [--seeds 2 3 4]
       [--png docs/reproduction_seed000.png]

The title names the seeds and the dates and commits the run files record."""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont
from reproduce import HUMAN, PAPER, load_runs

import _common  # noqa: F401

METHODS = list(PAPER["map1"])
COLOURS = {"human/kNN": (120, 120, 120), "human/learned": (31, 119, 180), "learned/learned": (214, 39, 40)}
PAPER_COLOUR = (0, 0, 0)


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType sizes
        return ImageFont.load_default()


def load(out: Path, maps: list[str], seeds: list[int]) -> dict:
    """(map, method) -> [(seed, run)] of the saved runs, in seed order."""
    runs = {}
    for (map_name, method, seed), run in sorted(load_runs(out, maps, METHODS, seeds, None).items()):
        runs.setdefault((map_name, method), []).append((seed, run))
    return runs


def draw(runs: dict, maps: list[str], path: Path, title: str) -> None:
    width, height = 560 * len(maps) + 120, 560
    img = Image.new("RGB", (width, height), "white")
    d = ImageDraw.Draw(img)
    font, small = _font(16), _font(13)
    d.text((width / 2, 20), title, fill="black", font=font, anchor="mm")
    values = [r["metrics"]["rmse"] for v in runs.values() for _, r in v]
    values += [PAPER[m][k][1] for m in maps for k in METHODS]
    lo, hi = 0.0, max(values) * 1.15
    for n, map_name in enumerate(maps):
        left, top, right, bottom = 100 + 560 * n, 60, 100 + 560 * n + 470, height - 110

        def py(v: float, top=top, bottom=bottom) -> float:
            return bottom - (v - lo) / (hi - lo) * (bottom - top)

        d.text(((left + right) / 2, top - 14), map_name, fill="black", font=font, anchor="mm")
        tick = 0.02
        for k in range(int(hi / tick) + 1):
            y = py(k * tick)
            d.line([left, y, right, y], fill=(228, 228, 228))
            d.line([left - 5, y, left, y], fill="black")
            d.text((left - 8, y), f"{k * tick:.2f}", fill="black", font=small, anchor="rm")
        d.rectangle([left, top, right, bottom], outline="black")
        slot = (right - left) / len(METHODS)
        for j, method in enumerate(METHODS):
            x = left + slot * (j + 0.5)
            colour = COLOURS[method]
            got = runs.get((map_name, method), [])
            rmse = [r["metrics"]["rmse"] for _, r in got]
            if rmse:
                mean = statistics.mean(rmse)
                std = statistics.stdev(rmse) if len(rmse) > 1 else 0.0
                d.rectangle([x - 30, py(mean), x + 30, py(0)], fill=tuple(int(c + (255 - c) * 0.65) for c in colour),
                            outline=colour)
                d.line([x, py(mean - std), x, py(mean + std)], fill=colour, width=2)
                for y in (py(mean - std), py(mean + std)):
                    d.line([x - 8, y, x + 8, y], fill=colour, width=2)
                for i, v in enumerate(rmse):
                    cx = x - 16 + 32 * i / max(1, len(rmse) - 1)
                    d.ellipse([cx - 4, py(v) - 4, cx + 4, py(v) + 4], fill=colour, outline="white")
                beacons = [r["metrics"]["num_beacons"] for _, r in got]
                b = f"{statistics.mean(beacons):.0f}" if len(set(beacons)) == 1 else f"{statistics.mean(beacons):.1f}"
                d.text((x, bottom + 26), f"{b} beacons", fill="black", font=small, anchor="mm")
            paper_beacons, paper_rmse, _ = PAPER[map_name][method]
            y = py(paper_rmse)
            d.polygon([(x + 44, y - 7), (x + 51, y), (x + 44, y + 7), (x + 37, y)], fill=PAPER_COLOUR)
            label = method.replace("human", HUMAN[map_name]).replace("/", " / ")
            d.text((x, bottom + 10), label, fill="black", font=small, anchor="mm")
            d.text((x, bottom + 42), f"paper: {paper_beacons}", fill=(80, 80, 80), font=small, anchor="mm")
    label = "RMSE (map units; the map is 1 wide)"
    box = d.textbbox((0, 0), label, font=font)
    text = Image.new("RGBA", (box[2] + 4, box[3] + 4), (255, 255, 255, 0))
    ImageDraw.Draw(text).text((2, 2), label, fill="black", font=font)
    text = text.rotate(90, expand=True)
    img.paste(text, (14, int(height / 2 - text.height / 2)), text)
    legend = (
        "bar: mean over seeds; whiskers: ± 1 std; dots: one seed each; diamond: the paper's Tables I/II (full budget)"
    )
    d.text((width / 2, height - 22), legend, fill=(60, 60, 60), font=small, anchor="mm")
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--out-dir", type=Path, default=Path("runs/reproduce"))
    parser.add_argument("--maps", nargs="+", default=["map1", "map2"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[2, 3, 4])
    parser.add_argument("--png", type=Path, default=Path("docs/reproduction_seed000.png"))
    args = parser.parse_args()
    runs = load(args.out_dir, args.maps, args.seeds)
    seeds = sorted({s for v in runs.values() for s, _ in v})
    recorded = [r for v in runs.values() for _, r in v]
    note = (
        ", ".join(sorted({r["date"] for r in recorded}))
        + ", commit "
        + ", ".join(sorted({r["commit"] for r in recorded}))
    )
    title = f"Seed 000 Tables I/II, quick preset and protocol, held-out seeds {', '.join(map(str, seeds))} ({note})"
    draw(runs, args.maps, args.png, title)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
