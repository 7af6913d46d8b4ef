"""Occupancy grids to walls, and the .occ reader on a grid of the real (CC0) dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.sim.maps import MAX_WALLS
from beaconlib.sim.occupancy import OccupancyGrid, from_occupancy, occupancy_walls, read_occ

GRID = Path(__file__).resolve().parents[2] / "data" / "tetam" / "tetam_0.2.occ"
# ground-truth positions (m) from the dataset's tracks (trk/*_all_sensors.mbd), a person
# walking with the beacon: they must lie in free cells
TRACK_POSITIONS = [
    (11.711, 4.129), (5.608, 6.449), (9.390, 12.998), (5.893, 5.454), (9.689, 12.696),
    (18.031, 8.465), (13.963, 8.328), (7.438, 8.519), (17.974, 4.355), (13.768, 4.191),
    (7.407, 4.195), (11.485, 4.171), (11.513, 11.430), (15.671, 8.420), (12.813, 8.557),
    (17.755, 4.614), (11.472, 5.962), (5.769, 8.758), (11.707, 5.324), (5.911, 8.713),
]


def grid(*rows: str) -> np.ndarray:
    """Rows as strings, the first row y = 0 ('#' blocked)."""
    return np.array([[c == "#" for c in row] for row in rows])


def as_set(walls: np.ndarray) -> set:
    return {tuple(sorted([(w[0], w[1]), (w[2], w[3])])) for w in np.round(walls, 9).tolist()}


def test_a_single_blocked_cell_is_four_walls():
    walls = occupancy_walls(grid("...", ".#.", "..."), 0.5)
    assert as_set(walls) == as_set(np.array([[0.5, 0.5, 1, 0.5], [0.5, 1, 1, 1], [0.5, 0.5, 0.5, 1], [1, 0.5, 1, 1]]))


def test_a_bar_is_merged_into_four_walls():
    walls = occupancy_walls(grid(".....", ".###.", "....."), 1.0)
    assert as_set(walls) == as_set(np.array([[1, 1, 4, 1], [1, 2, 4, 2], [1, 1, 1, 2], [4, 1, 4, 2]]))


def test_an_l_shape_is_six_walls():
    walls = occupancy_walls(grid("....", ".##.", ".#..", "...."), 1.0)
    assert len(walls) == 6
    assert as_set(walls) == as_set(np.array([
        [1, 1, 3, 1], [3, 1, 3, 2], [3, 2, 2, 2], [2, 2, 2, 3], [2, 3, 1, 3], [1, 3, 1, 1]]))


def test_the_grid_edge_counts_as_free():
    plan = from_occupancy(grid("##", "##"), 2.0)
    assert len(plan.walls) == 4 and plan.width == 4 and plan.height == 4
    assert len(from_occupancy(grid("..", ".."), 1.0).walls) == 0


def test_bad_grids_are_refused():
    with pytest.raises(BeaconLabError, match="2-D") as caught:
        from_occupancy(np.zeros(3, dtype=bool), 1.0)
    assert caught.value.field == "blocked"
    with pytest.raises(BeaconLabError) as caught:
        from_occupancy(grid("#"), 0.0)
    assert caught.value.field == "cell"
    dots = np.zeros((120, 120), dtype=bool)
    dots[::2, ::2] = True  # 3,600 lone cells, 4 walls each
    with pytest.raises(BeaconLabError, match=f"needs 14400 walls, more than {MAX_WALLS}") as caught:
        from_occupancy(dots, 1.0)
    assert caught.value.field == "walls"


def test_the_real_grid_converts_within_max_walls_on_cell_boundaries():
    occ = read_occ(GRID)
    assert occ.blocked.shape == (90, 105) and occ.cell == 0.2
    assert occ.origin == pytest.approx((-0.1, -0.1))
    plan = from_occupancy(occ, name="tetam")
    assert 0 < len(plan.walls) <= MAX_WALLS
    assert plan.width == pytest.approx(21.0) and plan.height == pytest.approx(18.0)
    ends = plan.walls / occ.cell
    assert np.allclose(ends, np.round(ends), atol=1e-9)  # on cell corners
    ends = np.round(ends).astype(int)
    horizontal = ends[:, 1] == ends[:, 3]
    assert (horizontal | (ends[:, 0] == ends[:, 2])).all()  # axis-aligned
    padded = np.pad(occ.blocked, 1)  # outside is free
    for x1, y1, x2, y2 in ends:  # every unit edge along a wall separates blocked from free
        if y1 == y2:
            for x in range(min(x1, x2), max(x1, x2)):
                assert padded[y1, x + 1] != padded[y1 + 1, x + 1]
        else:
            for y in range(min(y1, y2), max(y1, y2)):
                assert padded[y + 1, x1] != padded[y + 1, x1 + 1]
    # merged: no two walls on one line touch end to end
    keys = {}
    for x1, y1, x2, y2 in ends:
        line = ("h", y1) if y1 == y2 else ("v", x1)
        lo, hi = sorted((x1, x2) if y1 == y2 else (y1, y2))
        keys.setdefault(line, []).append((lo, hi))
    for spans in keys.values():
        spans.sort()
        assert all(a[1] < b[0] for a, b in zip(spans, spans[1:], strict=False))


def test_the_track_positions_lie_in_free_cells():
    occ = read_occ(GRID)
    xy = np.array(TRACK_POSITIONS) - np.array(occ.origin)
    ix, iy = np.floor(xy / occ.cell).astype(int).T
    assert not occ.blocked[iy, ix].any()
    readme = read_occ(GRID, blocked_value=0)  # the README's reading puts them all in blocked cells
    assert readme.blocked[iy, ix].all()


def test_from_occupancy_takes_a_grid_or_an_array():
    occ = OccupancyGrid(blocked=grid(".#"), cell=0.5)
    assert np.array_equal(from_occupancy(occ).walls, from_occupancy(occ.blocked, 0.5).walls)


@pytest.mark.parametrize("text, field, message", [
    ("", "occ", "empty"),
    ("nonsense\n", "line 1", "header"),
    ("[[0, 0], [1, 0]]::1\n[0, 0]::1\n", "occ", "2 x 1 = 2 cells"),
    ("[[0, 0], [1, 0]]::1\n[0, 0]::1\n[0.5, 0]::1\n", "line 3", "not a grid point"),
    ("[[0, 0], [1, 0]]::1\n[0, 0]::1\n[0, 0]::0\n", "line 3", "twice"),
    ("[[0, 0], [1, 0]]::1\n[0, 0]::1\n[1, 0]::2\n", "line 3", "::0"),
])
def test_bad_occ_files_name_the_line(text, field, message):
    with pytest.raises(BeaconLabError, match=message) as caught:
        read_occ(text if "\n" in text else text + "\n")
    assert caught.value.field == field


def test_a_small_occ_text_reads():
    occ = read_occ("[[0, 0], [1, 0]]::1\n[1, 0]::1\n[0, 0]::0\n")
    assert occ.blocked.tolist() == [[False, True]] and occ.origin == (-0.5, -0.5)
