from __future__ import annotations

import json
import math

import numpy as np
import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.sim.maps import MAX_WALLS, from_dict, grid_sites, load_map, parse_nbp


@pytest.mark.parametrize("name,walls", [("map1", 89), ("map2", 128), ("map3", 237)])
def test_builtin_maps_are_scaled_to_map_units(name, walls):
    plan = load_map(name)
    assert plan.walls.shape == (walls, 4)
    assert plan.sites.shape == (625, 2)
    assert math.isclose(plan.width, 1.0) and math.isclose(plan.height, 0.7)
    assert plan.walls.max() <= 1.0 + 1e-12


def test_sites_follow_the_reference_grid_and_index_order():
    sites = grid_sites(1.0, 0.7, 25, 25)
    assert np.allclose(sites[0], [1 / 26, 0.7 / 26])
    assert np.allclose(sites[1], [2 / 26, 0.7 / 26])  # index iy * 25 + ix
    assert np.allclose(sites[25], [1 / 26, 1.4 / 26])


def test_json_round_trip(tmp_path):
    plan = load_map("map2")
    path = tmp_path / "m.json"
    plan.save_json(path)
    again = load_map(path)
    assert np.array_equal(again.walls, plan.walls)
    assert np.array_equal(again.sites, plan.sites)
    assert json.loads(path.read_text())["sites"] == {"nx": 25, "ny": 25}


def test_explicit_site_list():
    plan = from_dict({"name": "r", "width": 2, "height": 1, "walls": [[0, 0, 2, 0]], "sites": [[0.5, 0.5], [1.5, 0.5]]})
    assert plan.sites.shape == (2, 2)


@pytest.mark.parametrize(
    "data,field",
    [
        ({"width": 1, "height": 1, "walls": [[0, 0, 2, 0]], "sites": {"nx": 2, "ny": 2}}, "walls.0"),
        ({"width": 1, "height": 1, "walls": [[0.5, 0.5, 0.5, 0.5]], "sites": {"nx": 2, "ny": 2}}, "walls.0"),
        ({"width": 1, "height": 1, "walls": [], "sites": []}, "sites"),
        ({"width": 1, "height": 1, "walls": [], "sites": [[2, 0.5]]}, "sites.0"),
        ({"width": float("nan"), "height": 1, "walls": [], "sites": {"nx": 1, "ny": 1}}, "width"),
        ({"width": 1, "height": 1, "walls": [[0, 0, "a", 1]], "sites": {"nx": 1, "ny": 1}}, "walls.0"),
        ({"width": 1, "height": 1, "walls": [], "sites": {"nx": 1000, "ny": 1000}}, "sites"),
        ({"width": 1, "height": 1, "walls": [], "sites": {"nx": 1, "ny": 1}, "colour": 1}, "colour"),
    ],
)
def test_invalid_maps_name_the_field(data, field):
    with pytest.raises(BeaconLabError) as info:
        from_dict(data)
    assert info.value.field == field


def test_nbp_errors_name_the_line():
    with pytest.raises(BeaconLabError, match="line 3"):
        parse_nbp("1000 700\n25 25\n0 0 10\n")
    with pytest.raises(BeaconLabError, match="line 3"):
        parse_nbp("1000 700\n25 25\n0 0 inf 5\n")


def test_wall_cap():
    text = "1000 700\n2 2\n" + "0 0 10 10\n" * (MAX_WALLS + 1)
    with pytest.raises(BeaconLabError, match="at most"):
        parse_nbp(text)


def test_unknown_map_name():
    with pytest.raises(BeaconLabError, match="neither a built-in"):
        load_map("map9")


def test_map_file_errors_name_the_file_its_line_and_its_own_units(tmp_path):
    """Blank lines count: the bad wall is on line 6 of the file, in its raw coordinates."""
    path = tmp_path / "plan.txt"
    path.write_text("1000 700\n25 25\n0 0 100 0\n\n\n5000 0 5000 100\n")
    with pytest.raises(BeaconLabError) as info:
        load_map(path)
    assert info.value.field == "map"
    assert info.value.message == f"{path} line 6: wall '5000 0 5000 100' lies outside the 1000 x 700 map"
    path.write_text("1000 700\n25 25\n10 10 10 10\n")
    with pytest.raises(BeaconLabError, match="line 3: wall '10 10 10 10' has zero length"):
        load_map(path)
    broken = tmp_path / "plan.json"
    broken.write_text('{"name": "x",\n "width": }')
    with pytest.raises(BeaconLabError, match=r"plan.json: invalid JSON \(.*line 2\)"):
        load_map(broken)
