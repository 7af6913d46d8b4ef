"""SVG and DXF drawings to floor plans: the seed-000 authors' drawings give their text maps'
walls, and map 1 drawn as DXF lines on a layer reads back to its walls."""

from __future__ import annotations

import io
import math
from pathlib import Path

import ezdxf
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from beaconlib.errors import BeaconLabError
from beaconlib.sim.drawings import from_dxf, from_svg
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
    viewbox = from_svg(
        svg('<line x1="0" y1="0" x2="10" y2="5"/>', 'width="100" height="50" viewBox="0 0 10 5"'), scale=1.0
    )
    assert np.allclose(viewbox.walls, [[0, 0, 100, 50]])


def test_relative_and_absolute_path_commands():
    walls = from_svg(svg('<path d="m 10,10 20,0 0,10 M 50,40 L 60,40 l 0,-5 h -5 z"/>'), scale=1.0).walls
    expected = [
        [10, 10, 30, 10],
        [30, 10, 30, 20],
        [50, 40, 60, 40],
        [60, 40, 60, 35],
        [60, 35, 55, 35],
        [55, 35, 50, 40],
    ]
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


# --- DXF drawings (the files are made with ezdxf here) ---------------------------------------


def dxf_bytes(build, version: str = "R2010") -> bytes:
    """The DXF text of a new drawing that ``build(modelspace, document)`` fills."""
    doc = ezdxf.new(version)
    build(doc.modelspace(), doc)
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode(doc.encoding)


def map1_with_junk(msp, doc):
    doc.layers.add("walls")
    doc.layers.add("furniture")
    for x1, y1, x2, y2 in load_map("map1").walls:
        msp.add_line((x1, y1), (x2, y2), dxfattribs={"layer": "walls"})
    msp.add_line((-5, -5), (9, 9), dxfattribs={"layer": "furniture"})
    msp.add_lwpolyline([(2, 2), (3, 2), (3, 3)], close=True, dxfattribs={"layer": "furniture"})
    msp.add_text("office", dxfattribs={"layer": "walls"})


def test_map1_as_lines_on_a_layer_reads_back_to_map1(tmp_path):
    path = tmp_path / "office.dxf"
    path.write_bytes(dxf_bytes(map1_with_junk))
    plan, reference = from_dxf(path, layers=["walls"]), load_map("map1")
    assert plan.name == "office"
    assert len(plan.walls) == len(reference.walls)
    assert matching(plan.walls, reference.walls).max() <= 0.01
    assert plan.width == pytest.approx(reference.width) and plan.height == pytest.approx(reference.height)
    assert np.allclose(plan.sites, reference.sites)
    assert len(from_dxf(path, layers=["WALLS"]).walls) == len(reference.walls)  # case-insensitive, as in CAD


def test_all_layers_by_default_and_the_bounding_box_is_the_map(tmp_path):
    plan = from_dxf(dxf_bytes(map1_with_junk))
    assert len(plan.walls) == len(load_map("map1").walls) + 1 + 3
    assert plan.width == pytest.approx(14) and plan.height == pytest.approx(14)  # (-5, -5) .. (9, 9)
    assert plan.walls.min() == pytest.approx(0)  # moved to the origin


def test_scale_and_bounds(tmp_path):
    def build(msp, doc):
        msp.add_line((1000, 2000), (4000, 2000))  # mm
        msp.add_line((4000, 2000), (4000, 3000))
    plan = from_dxf(dxf_bytes(build), scale=0.001, bounds=(0, 0, 5000, 4000))
    assert plan.width == pytest.approx(5) and plan.height == pytest.approx(4)
    assert np.allclose(plan.walls, [[1, 2, 4, 2], [4, 2, 4, 3]])
    tight = from_dxf(dxf_bytes(build), scale=0.001)
    assert np.allclose(tight.walls, [[0, 0, 3, 0], [3, 0, 3, 1]]) and tight.width == pytest.approx(3)


def test_polylines_closed_open_with_bulges_and_3d():
    def build(msp, doc):
        msp.add_lwpolyline([(0, 0), (10, 0), (10, 5)], close=True)  # 3 walls, the closing one included
        msp.add_lwpolyline([(20, 0), (30, 0)])  # open: 1
        msp.add_lwpolyline([(40, 0, 0, 0, 1), (50, 0, 0, 0, 0)], format="xyseb")  # a half circle: 4 chords
        msp.add_polyline2d([(0, 10), (5, 10), (5, 15)])  # 2
        msp.add_polyline3d([(0, 20, 0), (5, 20, 7), (5, 25, 1)])  # 2, z dropped
        msp.add_line((60, 0, 0), (60, 0, 3))  # vertical in z: no length in the plan
    plan = from_dxf(dxf_bytes(build), curve_segments=4, bounds=(0, -10, 60, 30))
    assert len(plan.walls) == 3 + 1 + 4 + 2 + 2
    arc = plan.walls[4:8] - [0, 10, 0, 10]  # back to drawing y (ymin = -10)
    radius = np.hypot(arc[:, [0, 2]] - 45, arc[:, [1, 3]])
    assert np.allclose(radius, 5)
    assert np.allclose(plan.walls[3], [20, 10, 30, 10])


def test_an_old_drawing_in_its_codepage_reads():
    def build(msp, doc):
        doc.layers.add("Wände")
        msp.add_line((0, 0), (1, 1), dxfattribs={"layer": "Wände"})
    data = dxf_bytes(build, version="R12")
    assert "Wände".encode("cp1252") in data
    assert len(from_dxf(data, layers=["wände"]).walls) == 1


def test_a_dxf_drawing_over_max_walls_is_refused():
    def build(msp, doc):
        msp.add_lwpolyline([((i % 2) * 10, i * 0.01) for i in range(MAX_WALLS + 2)])
    with pytest.raises(BeaconLabError, match=f"more than {MAX_WALLS} walls") as caught:
        from_dxf(dxf_bytes(build))
    assert caught.value.field == "walls"


@pytest.mark.parametrize("data, options, field, message", [
    (b"hello, this is no drawing", {}, "dxf", "not a readable DXF"),
    (b"  0\nSECTION\n  2\nHEADER\n  9\n\xff", {}, "dxf", "not a readable DXF"),  # was StopIteration (fuzzing)
    (b"AutoCAD Binary DXF\r\n\x1a\x00" + bytes(40), {}, "dxf", "binary DXF"),
    ("map1", {"layers": ["doors"]}, "layers", "no layer 'doors'"),
    ("map1", {"layers": ["0"]}, "layers", "no LINE, LWPOLYLINE or POLYLINE"),
    ("empty", {}, "dxf", "no LINE, LWPOLYLINE or POLYLINE"),
    ("map1", {"layers": ["walls"], "bounds": (0, 0, 0.5, 0.5)}, "dxf LINE", "outside the bounds"),
    ("map1", {"bounds": (0, 0, -1, 1)}, "bounds", "xmax > xmin"),
    ("map1", {"scale": 0}, "scale", "positive"),
    ("map1", {"layers": "walls"}, "layers", "list of layer names"),
    ("map1", {"site_grid": (0, 3)}, "site_grid.nx", "positive integer"),
])
def test_bad_drawings_and_options_name_the_field(data, options, field, message):
    drawings = {"map1": dxf_bytes(map1_with_junk), "empty": dxf_bytes(lambda msp, doc: msp.add_text("x"))}
    with pytest.raises(BeaconLabError, match=message) as caught:
        from_dxf(drawings.get(data, data), **options)
    assert caught.value.field.startswith(field)
    assert "\n" not in str(caught.value)


def test_a_truncated_drawing_is_refused():
    data = dxf_bytes(map1_with_junk)
    with pytest.raises(BeaconLabError, match="not a readable DXF") as caught:
        from_dxf(data[: len(data) // 2] + b"\n  0\nXYZ\n")
    assert caught.value.field == "dxf"


def test_a_missing_dxf_file_is_refused(tmp_path):
    with pytest.raises(BeaconLabError, match="neither DXF text nor a file"):
        from_dxf(tmp_path / "none.dxf")
