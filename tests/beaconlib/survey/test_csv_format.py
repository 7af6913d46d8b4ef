"""The common survey CSV shape, UJIIndoorLoc's names included, its one-line errors, and the
writer that gives the same survey back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.survey.csv_format import read_survey, write_survey
from beaconlib.survey.dataset import Survey
from beaconlib.survey.tetam import read_tetam

TETAM = Path(__file__).resolve().parents[2] / "data" / "tetam"


@pytest.fixture
def files(tmp_path):
    tx = tmp_path / "tx.csv"
    tx.write_text("id,x,y,z\nap1,0,0,2.5\nap2,10,0,2.5\nap3,5,8,3\n")
    pts = tmp_path / "points.csv"
    pts.write_text("x,y,group,ap1,ap2,ap3\n1,1,day1,-40,-70,\n9,1,day1,-72,-41,100\n5,6,day2,NaN,-65,-38\n")
    return pts, tx


def test_a_survey_reads_with_not_heard_as_nan(files):
    survey = read_survey(*files)
    assert survey.transmitters == ["ap1", "ap2", "ap3"] and survey.transmitter_z.tolist() == [2.5, 2.5, 3.0]
    assert survey.xy.tolist() == [[1, 1], [9, 1], [5, 6]] and survey.groups == ["day1", "day2"]
    expected = np.array([[-40, -70, np.nan], [-72, -41, np.nan], [np.nan, -65, -38]])
    assert np.array_equal(survey.rssi, expected, equal_nan=True)
    train, test = survey.split(["day1"], ["day2"])
    assert (len(train), len(test)) == (2, 1) and test.rssi[0, 2] == -38
    assert survey.summary()["heard_fraction"] == pytest.approx(6 / 9)


def test_uji_style_names_load_without_new_code(tmp_path):
    tx = tmp_path / "waps.csv"
    tx.write_text("id,x,y\nWAP001,0,0\nWAP002,3,4\n")
    pts = tmp_path / "uji.csv"
    pts.write_text("WAP001,WAP002,LONGITUDE,LATITUDE,FLOOR,BUILDINGID,USERID\n-80,100,-7541.2,4864921.9,2,1,11\n"
                   "100,-55,-7539.0,4864925.0,2,1,11\n")
    survey = read_survey(pts, tx, columns={"x": "LONGITUDE", "y": "LATITUDE", "floor": "FLOOR", "group": "BUILDINGID"},
                         ignore=["USERID"])
    assert survey.floor.tolist() == [2, 2] and survey.groups == ["1"]
    assert np.array_equal(survey.rssi, [[-80, np.nan], [np.nan, -55]], equal_nan=True)


@pytest.mark.parametrize("points, needle", [
    ("x,y,ap1\n1,1,-40\n2,inf,-50\n", "line 3, column 'y': must be a finite number, got 'inf'"),
    ("x,y,ap1\n1,1,-140\n", "line 2, column 'ap1': RSSI -140 dBm outside [-130, 0]"),
    ("x,y,ap1\n1,1,12\n", "line 2, column 'ap1': RSSI 12 dBm outside [-130, 0]"),
    ("x,y,ap9\n1,1,-40\n", "line 1, column 'ap9': names no transmitter of tx.csv"),
    ("y,ap1\n1,-40\n", "line 1, column 'x': required coordinate column missing"),
    ("x,y,ap1\n1,1\n", "line 2, column 'ap1': 2 values for 3 columns"),
    ("x,y,ap1\n1,one,-40\n", "line 2, column 'y': not a number: 'one'"),
])
def test_bad_rows_are_one_line_naming_file_line_and_column(tmp_path, points, needle):
    tx = tmp_path / "tx.csv"
    tx.write_text("id,x,y\nap1,0,0\n")
    pts = tmp_path / "p.csv"
    pts.write_text(points)
    with pytest.raises(BeaconLabError) as info:
        read_survey(pts, tx)
    assert needle in info.value.message and str(pts) in info.value.message and "\n" not in info.value.message


def test_bad_transmitter_files_and_splits_are_refused(tmp_path, files):
    tx = tmp_path / "dup.csv"
    tx.write_text("id,x,y\nap1,0,0\nap1,1,1\n")
    with pytest.raises(BeaconLabError, match="line 3, column 'id': transmitter 'ap1' listed twice"):
        read_survey(files[0], tx)
    survey = read_survey(*files)
    with pytest.raises(BeaconLabError, match="unknown group"):
        survey.split(["day3"], ["day2"])
    with pytest.raises(BeaconLabError, match="in both train and test"):
        survey.split(["day1"], ["day1"])


def assert_same_survey(a: Survey, b: Survey) -> None:
    assert a.transmitters == b.transmitters and np.array_equal(a.transmitter_xy, b.transmitter_xy)
    for left, right in ((a.transmitter_z, b.transmitter_z), (a.transmitter_floor, b.transmitter_floor),
                        (a.z, b.z), (a.floor, b.floor)):
        assert (left is None) == (right is None) and (left is None or np.array_equal(left, right))
    assert np.array_equal(a.xy, b.xy) and a.group.tolist() == b.group.tolist()
    assert np.array_equal(a.rssi, b.rssi, equal_nan=True)


def test_a_written_survey_reads_back_the_same(tmp_path, files):
    original = read_survey(*files)
    write_survey(original, tmp_path / "p.csv", tmp_path / "t.csv")
    again = read_survey(tmp_path / "p.csv", tmp_path / "t.csv")
    assert_same_survey(original, again)
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "id,x,y,z"
    assert (tmp_path / "p.csv").read_text().splitlines()[:2] == ["x,y,group,ap1,ap2,ap3", "1.0,1.0,day1,-40.0,-70.0,"]


def test_floors_awkward_ids_and_exact_floats_survive_the_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    n = 7
    rssi = rng.uniform(-130, 0, (n, 3))
    rssi[rng.random((n, 3)) < 0.3] = np.nan
    survey = Survey(["ap,1", 'ap"2', " WAP 3"], rng.normal(size=(3, 2)), None, np.array([0.0, 1.0, 2.0]),
                    rng.normal(size=(n, 2)) * 1e3, rng.normal(size=n), np.array([0.0, 1.0] * 3 + [2.0]),
                    np.array(["a b", "1", "x,y"] * 2 + ["g"], dtype=object), rssi)
    write_survey(survey, tmp_path / "p.csv", tmp_path / "t.csv")
    again = read_survey(tmp_path / "p.csv", tmp_path / "t.csv")
    # ids are stripped by the reader (" WAP 3" -> "WAP 3"); everything else comes back bit for bit
    assert again.transmitters == ["ap,1", 'ap"2', "WAP 3"]
    assert_same_survey(Survey(again.transmitters, *[getattr(survey, f) for f in (
        "transmitter_xy", "transmitter_z", "transmitter_floor", "xy", "z", "floor", "group", "rssi")]), again)


def test_a_tetam_survey_written_out_reads_back_the_same(tmp_path):
    survey = read_tetam(TETAM, sets=("set_1",))
    write_survey(survey, tmp_path / "p.csv", tmp_path / "t.csv")
    assert_same_survey(survey, read_survey(tmp_path / "p.csv", tmp_path / "t.csv"))


def test_a_transmitter_named_like_a_points_column_is_refused(tmp_path):
    survey = Survey(["x"], np.zeros((1, 2)), None, None, np.zeros((1, 2)), None, None,
                    np.array(["g"], dtype=object), np.full((1, 1), -50.0))
    with pytest.raises(BeaconLabError, match=r"transmitter id\(s\) \['x'\]"):
        write_survey(survey, tmp_path / "p.csv", tmp_path / "t.csv")
