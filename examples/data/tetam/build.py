"""Build this folder's small copy of the tetam BLE dataset (CC0) from the full one:

    .venv/bin/python examples/data/tetam/build.py /path/to/ble-rssi-tetam

- ``map.json``: the floor plan of the 0.2 m occupancy grid (``occ/tetam_0.2.occ``; blocked
  cells' outlines as merged walls, ``beaconlib.from_occupancy``), 21 m x 18 m;
- ``points.csv`` + ``transmitters.csv``: the generic survey CSV pair (``beaconlib.read_survey``)
  of ``hst/set_1``, ``hst/set_2`` (one-second windows, at most ``--per-point`` per surveyed
  point, evenly spread over its recording) and the 9 tracks of ``trk/`` (one-second windows,
  all of them). The 12 receivers are the transmitters (the reciprocal case).

Coordinates are the map's: the dataset's plus 0.1 m (the grid's cells are centred on the
dataset's grid points, so the map's (0, 0) is the dataset's (-0.1, -0.1); see
``beaconlib.sim.occupancy``). Readings are each window's mean RSSI rounded to 0.1 dB,
positions to 1 mm; heights are kept."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from beaconlib import from_occupancy, read_occ, read_tetam, write_survey
from beaconlib.survey.run import thin

HERE = Path(__file__).resolve().parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="the full dataset (its cnf/, hst/, trk/, occ/)")
    parser.add_argument("--per-point", type=int, default=20, help="windows kept per surveyed point")
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args()
    grid = read_occ(args.root / "occ" / "tetam_0.2.occ")
    plan = from_occupancy(grid, name="tetam")
    plan.save_json(args.out / "map.json")
    origin = np.array(grid.origin)
    survey = thin(read_tetam(args.root), args.per_point)
    survey = replace(
        survey,
        xy=np.round(survey.xy - origin, 3),
        transmitter_xy=np.round(survey.transmitter_xy - origin, 3),
        rssi=np.round(survey.rssi, 1),
        z=np.round(survey.z, 3),
    )
    write_survey(survey, args.out / "points.csv", args.out / "transmitters.csv")
    counts = {g: int((survey.group == g).sum()) for g in survey.groups}
    print(f"{len(survey)} samples {counts}; {len(plan.walls)} walls; {survey.dropped} readings dropped")


if __name__ == "__main__":
    main()
