"""The worst input each upload reader accepts at the default limits (``beaconlib.limits``),
timed and its memory measured: one case per process, reading the file as the service does
(the reader, and for surveys the archive unpacked and the CSV pair written back out).

    OMP_NUM_THREADS=1 nice -n 15 python benchmarks/upload_cost.py [--only NAME] [--repeats 3]

Prints one line per case: seconds (best of the repeats), the peak memory the read reached
over what the process held before it (MB), and the input's size. The limits are set
so every case stays under ~5 s and ~200 MB on a 2-core machine (docs/benchmarks.md)."""

from __future__ import annotations

import argparse
import gzip
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from beaconlib.limits import DEFAULT_LIMITS as L  # noqa: E402
from benchmarks._common import peak_rss_mb  # noqa: E402

W = L.walls - 1  # walls a map may have, with a margin for the rounding of counts


def nbp() -> bytes:
    lines = ["1000000 1000000", "100 100"] + [f"{i % 999} {i % 997} {i % 999 + 1} {i % 997 + 1}" for i in range(W)]
    return "\n".join(lines).encode()


def json_map() -> bytes:
    return json.dumps({"name": "m", "width": 1000.0, "height": 1000.0,
                       "walls": [[i % 999, i % 997, i % 999 + 1.5, i % 997 + 1.5] for i in range(W)],
                       "sites": [[i % 1000 + 0.5, i % 997 + 0.5] for i in range(10_000)]}).encode()


def svg_elements() -> bytes:
    """As many lines as the points allow (4 each), the other elements empty groups."""
    lines = min(L.svg_vertices // 4, L.svg_elements) - 4
    groups = max(L.svg_elements - lines - 4, 0)
    body = "".join(f'<line x1="{i % 1000}" y1="{i % 997}" x2="{i % 1000 + (1 if i < W else 0)}" y2="{i % 997}"/>'
                   for i in range(lines)) + "<g/>" * groups
    return f'<svg width="1000" height="1000">{body}</svg>'.encode()


def svg_path() -> bytes:
    pairs = (L.svg_vertices - 10) // 2  # points: a move and a line each; zero-length past the walls
    d = " ".join(f"M {i % 1000} {i % 997} L {i % 1000 + (1 if i < W else 0)} {i % 997}" for i in range(pairs))
    return f'<svg width="1000" height="1000"><path d="{d}"/></svg>'.encode()


def svg_uses() -> bytes:
    """A use tree doubling at each level, as many elements expanded as the limit allows."""
    levels = 8  # the definitions and the use of the top one: ~5 * 2**9 elements expanded
    defs = ['<line id="l0" x1="0" y1="0" x2="10" y2="10"/>']
    defs += [f'<g id="l{i}"><use href="#l{i - 1}"/><use href="#l{i - 1}" x="1"/></g>' for i in range(1, levels + 1)]
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="1000" height="1000"><defs>{"".join(defs)}</defs>'
            f'<use href="#l{levels}"/></svg>').encode()


def _dxf(entities: str) -> bytes:
    return f"0\nSECTION\n2\nENTITIES\n{entities}0\nENDSEC\n0\nEOF\n".encode()


def dxf_lines() -> bytes:
    count = min(L.dxf_entities, L.dxf_vertices) - 10
    return _dxf("".join(f"0\nLINE\n8\n0\n10\n{i % 1000}\n20\n{i % 997}\n11\n{i % 1000 + (1 if i < W else 0)}\n21\n"
                        f"{i % 997}\n" for i in range(count)))


def dxf_polyline() -> bytes:
    count = min(L.dxf_vertices - 10, W)
    points = "".join(f"10\n{i % 1000}\n20\n{(i // 1000) * 2 + (i % 2)}\n" for i in range(count))
    return _dxf(f"0\nLWPOLYLINE\n5\n2F\n100\nAcDbEntity\n8\n0\n100\nAcDbPolyline\n90\n{count}\n70\n0\n{points}")


def occ() -> bytes:
    side = 700  # 490,000 cells: the most an 8 MB file holds
    lines = [f"[[0, 0], [{side - 1}, {side - 1}]]::1"]
    lines += [f"[{x}, {y}]::{1 if (x // 50 + y // 50) % 2 and x % 50 < 40 else 0}"
              for y in range(side) for x in range(side)]
    return "\n".join(lines).encode()


def png() -> bytes:
    import numpy as np
    from PIL import Image

    side = int(L.grid_cells**0.5)
    grid = np.zeros((side, side), dtype=bool)
    for k in range(0, side - 20, 40):  # ~2,500 blocks: ~10,000 walls
        grid[k:k + 20, :: 40] = True
    image = Image.fromarray(~grid)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def _survey(rows: int, transmitters: int) -> tuple[bytes, bytes]:
    ids = [f"t{i}" for i in range(transmitters)]
    tx = ("id,x,y\n" + "".join(f"{t},{i % 100},{i // 100}\n" for i, t in enumerate(ids))).encode()
    body = io.StringIO()
    body.write("x,y,group," + ",".join(ids) + "\n")
    for i in range(rows):
        body.write(f"{i % 97}.5,{i % 89}.25,g{i % 4}," + ",".join(str(-40 - (i + j) % 80) for j in range(transmitters))
                   + "\n")
    return body.getvalue().encode(), tx


def csv_rows() -> tuple[bytes, bytes]:
    """The most rows (points), as many transmitters as the cells then allow."""
    transmitters = L.survey_cells // L.survey_points - 3  # x, y and group are columns too
    return _survey(min(L.survey_points, L.survey_cells // (transmitters + 3)) - 1, transmitters)


def csv_columns() -> tuple[bytes, bytes]:
    """The most transmitters, as many rows as the cells then allow."""
    transmitters = min(L.survey_transmitters, L.survey_columns - 3)
    return _survey(L.survey_cells // (transmitters + 3) - 1, transmitters)


def tetam() -> bytes:
    """The most readings an archive may hold, as fingerprint files of 12 receivers."""
    receivers = {f"r{i}": [[i, i % 3, 1.0], 0, f"s{i}"] for i in range(12)}
    files = {"cnf/tetam.dev": ("Dongles:" + json.dumps(receivers) + "\n").encode()}
    per_file, points = 2_000, (L.tetam_readings - 10) // 2_000
    for p in range(points):
        text = "".join(f"{1e9 + k * 0.1:.1f},r{k % 12},b,-{40 + k % 60}\n" for k in range(per_file))
        files[f"hst/set_1/s{p % 12}_{p}.5_{p % 7}.5_1.0.mbd.gz"] = gzip.compress(text.encode(), 1, mtime=0)
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


CASES = {"nbp": nbp, "json": json_map, "svg-elements": svg_elements, "svg-path": svg_path, "svg-uses": svg_uses,
         "dxf-lines": dxf_lines, "dxf-polyline": dxf_polyline, "occ": occ, "png": png, "csv-rows": csv_rows,
         "csv-columns": csv_columns, "tetam": tetam}


def rss_mb() -> float:
    """The process's resident memory now (peak_rss_mb is the high-water mark)."""
    return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def read(case: str, folder: Path):
    """The service's work on the case's files in ``folder`` (the reader's, the write back)."""
    from beaconlib import (
        from_dict,
        from_dxf,
        from_occupancy,
        from_png,
        from_svg,
        parse_nbp,
        read_occ,
    )
    from service import survey_files
    from service.artifacts import ArtifactStore

    data = (folder / "input").read_bytes() if (folder / "input").exists() else None
    if case == "nbp":
        return parse_nbp(data.decode(), name="m", limits=L)
    if case == "json":
        from service.edge import parse_strict_json
        from service.schemas import MapIn

        return from_dict(MapIn.model_validate(parse_strict_json(data)).model_dump(), limits=L)
    if case.startswith("svg"):
        return from_svg(data.decode(), name="m", limits=L)
    if case.startswith("dxf"):
        return from_dxf(data, name="m", limits=L)
    if case == "occ":
        grid = read_occ(data.decode(), limits=L)
        return from_occupancy(grid, cell=grid.cell, name="m", limits=L)
    if case == "png":
        return from_png(data, scale=0.1, name="m", limits=L)
    work = folder / "work"
    work.mkdir()
    store = ArtifactStore(folder / "store")
    if case.startswith("csv"):
        with open(folder / "points", "rb") as p, open(folder / "transmitters", "rb") as t:
            survey = survey_files.read_csv_pair(p, t, points_filename="p.csv", columns={}, ignore=[], folder=work,
                                                limits=L)
        return survey_files.store_survey(survey, store, work, "points")
    with open(folder / "input", "rb") as archive:
        survey = survey_files.read_tetam_archive(archive, folder=work, limits=L)
    return survey_files.store_survey(survey, store, work, "archive")


def child(case: str, folder: Path, repeats: int) -> None:
    import shutil

    import beaconlib  # noqa: F401 (the imports' memory is not the read's)
    import service.survey_files  # noqa: F401

    for path in folder.iterdir():
        path.read_bytes()  # the file in memory (page cache) as an upload's would be
    best, before = float("inf"), rss_mb()  # the peak the read reaches, over what is held before it
    for attempt in range(repeats):
        if (folder / "work").exists():
            shutil.rmtree(folder / "work")
            shutil.rmtree(folder / "store")
        started = time.perf_counter()
        read(case, folder)
        best = min(best, time.perf_counter() - started)
        if attempt == 0:
            added = peak_rss_mb() - before
    size = sum(p.stat().st_size for p in folder.iterdir() if p.is_file())
    print(json.dumps({"case": case, "seconds": round(best, 3), "peak_added_mb": round(added, 1),
                      "input_mb": round(size / 1e6, 2)}), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", action="append", choices=sorted(CASES))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--folder", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args.child, Path(args.folder), args.repeats)
    for case in args.only or CASES:
        with tempfile.TemporaryDirectory(prefix="upload-cost-") as scratch:
            folder = Path(scratch)
            made = CASES[case]()
            if isinstance(made, tuple):
                (folder / "points").write_bytes(made[0])
                (folder / "transmitters").write_bytes(made[1])
            else:
                (folder / "input").write_bytes(made)
            out = subprocess.run([sys.executable, __file__, "--child", case, "--folder", str(folder),
                                  "--repeats", str(args.repeats)], capture_output=True, text=True)
            if out.returncode != 0:
                print(json.dumps({"case": case, "error": out.stderr.strip().splitlines()[-1][:300]}), flush=True)
            else:
                print(out.stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
