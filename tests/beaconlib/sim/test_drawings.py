"""SVG drawings to floor plans: the seed-000 authors' drawings give their text maps' walls."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from beaconlib.errors import BeaconLabError
from beaconlib.sim.drawings import from_svg
from beaconlib.sim.maps import MAX_WALLS, load_map

DATA = Path(__file__).resolve().parents[2] / "data" / "nbp"
# the text maps round to 0.01 of the 1000-wide drawing; after the 1/1000 scale that is 1e-5
TOLERANCE = 0.01 / 1000


def svg(body: str, size: str = 'width="100" height="50"') -> str:
    return f'<svg xmlns="http://www.w3.org/2000/svg" {size}>{body}</svg>'


def matching(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The endpoint differences of the best one-to-one matching of walls ``a`` to ``b``
    (largest coordinate difference, endpoints in either order)."""
    forward = np.abs(a[:, None, :] - b[None, :, :]).max(-1)
    backward = np.abs(a[:, None, :] - b[None, :, [2, 3, 0, 1]]).max(-1)
    cost = np.minimum(forward, backward)
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols]


@pytest.mark.parametrize("name", ["map1", "map2"])
def test_the_authors_drawings_give_the_builtin_maps(name):
    plan, reference = from_svg(DATA / f"{name}.svg"), load_map(name)
    assert plan.name == name
    assert len(plan.walls) == len(reference.walls)
    differences = matching(plan.walls, reference.walls)
    assert len(differences) == len(reference.walls)
    assert differences.max() <= TOLERANCE
    assert math.isclose(plan.width, reference.width) and math.isclose(plan.height, reference.height)
    assert plan.site_grid == (25, 25) and np.allclose(plan.sites, reference.sites)


def test_text_and_path_read_alike():
    text = (DATA / "map1.svg").read_text()
    assert np.array_equal(from_svg(text).walls, from_svg(str(DATA / "map1.svg")).walls)
    assert from_svg(text).name == "drawing" and from_svg(text, name="x").name == "x"


def test_a_rect_is_four_walls():
    plan = from_svg(svg('<rect x="10" y="10" width="30" height="20"/>'), scale=1.0)
    expected = np.array([[10, 10, 40, 10], [40, 10, 40, 30], [40, 30, 10, 30], [10, 30, 10, 10]])
    assert np.allclose(plan.walls, expected)
    assert plan.width == 100 and plan.height == 50


def test_transforms_are_applied():
    body = '<g transform="translate(10,5)"><line x1="0" y1="0" x2="10" y2="0" transform="scale(2)"/></g>'
    assert np.allclose(from_svg(svg(body), scale=1.0).walls, [[10, 5, 30, 5]])
    rotated = '<rect x="1" y="1" width="3" height="2" transform="translate(10,5) rotate(90)"/>'
    walls = from_svg(svg(rotated), scale=1.0).walls
    assert np.allclose(walls[0], [9, 6, 9, 9])  # (x, y) -> (10 - y, 5 + x)
    viewbox = from_svg(svg('<line x1="0" y1="0" x2="10" y2="5"/>', 'width="100" height="50" viewBox="0 0 10 5"'), scale=1.0)
    assert np.allclose(viewbox.walls, [[0, 0, 100, 50]])


def test_relative_and_absolute_path_commands():
    walls = from_svg(svg('<path d="m 10,10 20,0 0,10 M 50,40 L 60,40 l 0,-5 h -5 z"/>'), scale=1.0).walls
    expected = [[10, 10, 30, 10], [30, 10, 30, 20], [50, 40, 60, 40], [60, 40, 60, 35], [60, 35, 55, 35], [55, 35, 50, 40]]
    assert np.allclose(walls, expected)


def test_polylines_polygons_and_scale():
    plan = from_svg(svg('<polyline points="0,0 10,10 20,0"/><polygon points="30,0 40,10 50,0"/>'), scale=0.5)
    assert len(plan.walls) == 5
    assert plan.width == 50 and np.allclose(plan.walls[0], [0, 0, 5, 5])


def test_curves_become_chords():
    plan = from_svg(svg('<circle cx="50" cy="25" r="10"/>'), scale=1.0, curve_segments=4)
    assert len(plan.walls) == 16
    radius = np.hypot(plan.walls[:, 0] - 50, plan.walls[:, 1] - 25)
    assert np.allclose(radius, 10)


def test_an_empty_drawing_is_refused():
    with pytest.raises(BeaconLabError, match="no walls") as caught:
        from_svg(svg('<text x="1" y="1">hall</text>'))
    assert caught.value.field == "svg"


def test_a_drawing_over_max_walls_is_refused():
    d = "M 0,0 " + " ".join(f"{(i % 2) * 10},{i * 0.001:.3f}" for i in range(1, MAX_WALLS + 2))
    with pytest.raises(BeaconLabError, match=f"more than {MAX_WALLS} walls") as caught:
        from_svg(svg(f'<path d="{d}"/>'), scale=1.0)
    assert caught.value.field == "walls"


@pytest.mark.parametrize("text, field, message", [
    (svg('<line id="w1" x1="0" y1="0" x2="200" y2="0"/>'), "svg line 'w1'", "outside the drawing"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><line x1="0" y1="0" x2="1" y2="0"/></svg>', "svg", "width and height"),
    ("<svg <", "svg", "well-formed"),
    ('<!DOCTYPE svg [<!ENTITY a "b">]>' + svg(""), "svg", "entity"),
])
def test_bad_drawings_name_the_problem(text, field, message):
    with pytest.raises(BeaconLabError, match=message) as caught:
        from_svg(text)
    assert caught.value.field == field


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(BeaconLabError, match="neither SVG text nor a file"):
        from_svg(tmp_path / "none.svg")
