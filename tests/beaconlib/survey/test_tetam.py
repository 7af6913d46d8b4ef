"""The tetam BLE layout, on a cut of the real files (tests/data/tetam, CC0)."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.survey.tetam import read_receivers, read_tetam, read_track

DATA = Path(__file__).resolve().parents[2] / "data" / "tetam"


def test_receivers_are_the_twelve_dongles():
    macs, aliases, xy, z = read_receivers(DATA / "cnf" / "tetam.dev")
    assert len(macs) == 12 and aliases["sensor10"] == "b827eb4521b4"
    assert xy[0].tolist() == [7.0, 7.09] and z[0] == pytest.approx(1.22)


def test_fingerprints_and_a_track_become_windows_of_mean_rssi():
    survey = read_tetam(DATA, sets=("set_1",))
    assert set(survey.groups) == {"set_1", "rectangular_with_rotation_all_sensors"}
    fingerprints = survey.subset(survey.group == "set_1")
    assert {tuple(p) for p in fingerprints.xy.tolist()} == {(0.16, 15.33), (0.16, 2.19)}
    # every window's sample is a mean of that window's readings: within the readings' range
    heard = fingerprints.rssi[np.isfinite(fingerprints.rssi)]
    assert heard.size and -130 <= heard.min() and heard.max() <= 0
    track = survey.subset(survey.group == "rectangular_with_rotation_all_sensors")
    assert len(track) >= 2 and np.isfinite(track.rssi).any(1).all()


def test_a_track_window_sits_at_the_mean_ground_truth_of_its_readings(tmp_path):
    macs, *_ = read_receivers(DATA / "cnf" / "tetam.dev")
    path = tmp_path / "t.mbd"
    rest = ",0,0,0,0,0,0,0,0,0"
    path.write_text(f"100.0,{macs[0]},b,-60,1.0,2.0,1.8{rest}\n100.5,{macs[1]},b,-70,3.0,2.0,1.8{rest}\n"
                    f"101.2,{macs[0]},b,-50,5.0,6.0,1.8{rest}\n")
    xy, z, rssi = read_track(path, macs, period=1.0)
    assert xy.tolist() == [[2.0, 2.0], [5.0, 6.0]] and z.tolist() == [1.8, 1.8]
    assert rssi[0, 0] == -60 and rssi[0, 1] == -70 and rssi[1, 0] == -50 and np.isnan(rssi[1, 1])


def test_out_of_range_readings_are_counted_or_refused_and_bad_lines_refused(tmp_path):
    root = tmp_path / "tetam"
    shutil.copytree(DATA, root)
    first = sorted((root / "hst" / "set_1").iterdir())[0]
    lines = gzip.open(first, "rt").read().splitlines()
    mac = lines[0].split(",")[1]
    with gzip.open(first, "wt") as f:
        f.write("\n".join([*lines, f"1569304600.0,{mac},b,62"]) + "\n")
    assert read_tetam(root, sets=("set_1",), tracks=False).dropped == 1
    with pytest.raises(BeaconLabError, match=rf"{first.name} line {len(lines) + 1}: RSSI 62 outside"):
        read_tetam(root, sets=("set_1",), tracks=False, strict=True)
    with gzip.open(first, "wt") as f:
        f.write("\n".join([*lines, "not,a,real,reading"]) + "\n")
    with pytest.raises(BeaconLabError, match=rf"{first.name} line {len(lines) + 1}: timestamp or RSSI"):
        read_tetam(root, sets=("set_1",), tracks=False)
