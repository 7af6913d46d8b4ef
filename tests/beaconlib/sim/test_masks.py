"""PNG masks to floor plans: rectangles drawn on an image, and the tetam occupancy grid
rendered as a PNG, give the occupancy reader's merged walls."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageDraw

from beaconlib.errors import BeaconLabError
from beaconlib.limits import DEFAULT_LIMITS, ReadLimits
from beaconlib.sim.maps import MAX_WALLS
from beaconlib.sim.masks import from_png, mask_grid
from beaconlib.sim.occupancy import MAX_CELLS, from_occupancy, read_occ

GRID = Path(__file__).resolve().parents[2] / "data" / "tetam" / "tetam_0.2.occ"


def png(image: Image.Image) -> bytes:
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def as_set(walls: np.ndarray) -> set:
    return {tuple(sorted([(w[0], w[1]), (w[2], w[3])])) for w in np.round(walls, 9).tolist()}


def rectangles() -> Image.Image:
    """A white 20 x 10 image with a black 3 x 2 block at columns 2..4, rows 1..2 and a black
    1 x 4 bar at column 10, rows 5..8 (PIL's rectangle includes both corners)."""
    image = Image.new("L", (20, 10), 255)
    draw = ImageDraw.Draw(image)
    draw.rectangle((2, 1, 4, 2), fill=0)
    draw.rectangle((10, 5, 10, 8), fill=0)
    return image


EXPECTED = [  # per pixel 0.5 map units; the top row is y = 0
    [1, 0.5, 2.5, 0.5], [1, 1.5, 2.5, 1.5], [1, 0.5, 1, 1.5], [2.5, 0.5, 2.5, 1.5],
    [5, 2.5, 5.5, 2.5], [5, 4.5, 5.5, 4.5], [5, 2.5, 5, 4.5], [5.5, 2.5, 5.5, 4.5],
]


def test_rectangles_give_their_outlines(tmp_path):
    path = tmp_path / "plan.png"
    rectangles().save(path)
    plan = from_png(path, scale=0.5)
    assert plan.name == "plan" and plan.width == 10 and plan.height == 5
    assert as_set(plan.walls) == as_set(np.array(EXPECTED))
    assert plan.site_grid == (25, 25)


def test_y_up_puts_the_bottom_row_at_zero():
    walls = from_png(png(rectangles()), scale=0.5, y_up=True).walls
    flipped = np.array(EXPECTED) * [1, -1, 1, -1] + [0, 5, 0, 5]
    assert as_set(walls) == as_set(flipped)


def test_which_value_is_blocked_is_explicit():
    image = rectangles()
    dark = mask_grid(png(image))
    assert dark.sum() == 3 * 2 + 4
    light = mask_grid(png(image), blocked="light")
    assert np.array_equal(light, ~dark)
    inverted = Image.eval(image, lambda v: 255 - v)
    assert as_set(from_png(png(inverted), 0.5, blocked="light").walls) == as_set(np.array(EXPECTED))


def test_grey_levels_are_thresholded_and_colours_and_alpha_read():
    image = Image.new("L", (4, 1))
    image.putdata([0, 100, 160, 255])
    assert mask_grid(png(image)).tolist() == [[True, True, False, False]]
    assert mask_grid(png(image), threshold=50).tolist() == [[True, False, False, False]]
    colour = Image.new("RGBA", (3, 1))
    colour.putdata([(200, 0, 0, 255), (0, 0, 0, 0), (255, 255, 0, 255)])  # red is dark, transparent is white
    assert mask_grid(png(colour)).tolist() == [[True, False, False]]
    deep = Image.fromarray(np.array([[0, 65535]], dtype=np.uint16))
    assert mask_grid(png(deep)).tolist() == [[True, False]]


def test_the_tetam_grid_as_a_png_gives_the_occupancy_walls():
    occ = read_occ(GRID)
    reference = from_occupancy(occ, name="tetam")
    picture = Image.fromarray(np.where(occ.blocked, 0, 255).astype(np.uint8))  # row iy = y index
    plan = from_png(png(picture), scale=occ.cell, name="tetam")
    assert 0 < len(plan.walls) <= MAX_WALLS
    assert as_set(plan.walls) == as_set(reference.walls)
    assert (plan.width, plan.height) == (reference.width, reference.height)
    upright = Image.fromarray(np.where(occ.blocked[::-1], 0, 255).astype(np.uint8))  # as a plot: y up
    assert as_set(from_png(png(upright), scale=occ.cell, y_up=True).walls) == as_set(reference.walls)


def test_a_grid_too_fine_for_max_walls_is_refused():
    dots = np.full((120, 120), 255, dtype=np.uint8)
    dots[::2, ::2] = 0  # 3,600 lone pixels, 4 walls each
    with pytest.raises(BeaconLabError, match=f"needs 14400 walls, more than {MAX_WALLS}") as caught:
        from_png(png(Image.fromarray(dots)), scale=0.1)
    assert caught.value.field == "walls"


@pytest.mark.parametrize("cells", [DEFAULT_LIMITS.grid_cells, MAX_CELLS])
def test_a_large_image_is_refused_before_it_is_decoded(cells):
    side = int(cells**0.5) + 1
    data = png(Image.new("1", (side, side), 1))
    with pytest.raises(BeaconLabError, match=f"more than {cells}.*grid_cells") as caught:
        from_png(data, scale=1.0, limits=ReadLimits(grid_cells=cells))
    assert caught.value.field == "png" and caught.value.limit == "grid_cells"


@pytest.mark.parametrize("data, options, field, message", [
    (b"GIF89a not a png", {}, "png", "not a PNG"),
    ("jpeg", {}, "png", "not a PNG"),
    ("truncated", {}, "png", "cannot be decoded"),
    ("plan", {"scale": 0.0}, "scale", "positive"),
    ("plan", {"scale": 1e6}, "scale", "more than"),
    ("plan", {"blocked": "black"}, "blocked", "'dark' or 'light'"),
    ("plan", {"threshold": 0}, "threshold", "[1, 255]"),
    ("plan", {"site_grid": (2, 0)}, "site_grid.ny", "positive integer"),
])
def test_bad_masks_and_options_name_the_field(data, options, field, message):
    jpeg = io.BytesIO()
    rectangles().save(jpeg, format="JPEG")
    whole = png(Image.fromarray(np.random.default_rng(0).integers(0, 2, (200, 200), dtype=np.uint8) * 255))
    images = {"plan": png(rectangles()), "jpeg": jpeg.getvalue(), "truncated": whole[: len(whole) // 2]}
    with pytest.raises(BeaconLabError, match=message) as caught:
        from_png(images.get(data, data), **{"scale": 0.5, **options})
    assert caught.value.field == field
    assert "\n" not in str(caught.value)


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(BeaconLabError, match="neither PNG bytes nor a file"):
        from_png(tmp_path / "none.png", scale=1.0)
