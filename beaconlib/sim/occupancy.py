"""Floor plans from occupancy grids: the walls are the boundaries between blocked and free
cells, merged into maximal straight runs (one wall per run, not one per cell edge).

A grid is a boolean array ``blocked[iy, ix]``; cell (iy, ix) covers
``[ix * cell, (ix + 1) * cell] x [iy * cell, (iy + 1) * cell]`` in map units, so the map is
``nx * cell`` x ``ny * cell``. Outside the grid counts as free: a blocked cell on the grid's
edge has a wall on the map's edge. Runs are merged along a line whichever side is blocked.

``read_occ`` reads the ``.occ`` files of the BLE RSSI dataset of Daniş et al. (CC0; GitHub
philotuxo/Position-Annotated-BLE-RSSI-Dataset): a header ``[[xmin, ymin], [xmax, ymax]]::cell``,
then ``[x, y]::v`` per cell in any order, the points ``xmin + k * cell`` for k = 0 ..
ceil((xmax - xmin) / cell). Two readings of the files, from the dataset's own ground truth
(its track positions, a person walking with the beacon), not from its README:

- the value 1 is **blocked** and 0 free, though the README says 1 is traversable: of the
  16,018 positions of the 9 tracks, 99.6% (0.1 m grid) and 99.3% (0.2 m) of those inside
  the grid fall in cells marked 0;
- a point is a cell's **centre**: so read, 98.1% of the track positions fall in 0-cells on
  the 0.5 m grid and 77.4% on the 1.0 m grid; read as the cell's lower-left corner, 88.7%
  and 29.2%.

So cell k covers ``[xmin + (k - 1/2) cell, xmin + (k + 1/2) cell]``, and the grid's
``origin`` (the dataset coordinates of the map's (0, 0)) is ``(xmin - cell/2, ymin - cell/2)``:
map coordinates are dataset coordinates minus the origin. ``blocked_value=0`` reads the
files as the README says (the same walls inside the grid; only the grid's edge differs).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beaconlib.errors import BeaconLabError, LimitExceeded
from beaconlib.limits import LOCAL_LIMITS, MAX_CELLS, ReadLimits  # noqa: F401 (MAX_CELLS: the ceiling of grid_cells)
from beaconlib.sim.files import read_capped
from beaconlib.sim.maps import MAX_EXTENT, FloorPlan, _check_grid, grid_sites

MAX_OCC_CHARS = 200_000_000
_ON_POINT = 1e-3  # how far from k * cell (in cells) a point may lie


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """``blocked[iy, ix]`` (bool), the cell size, and ``origin``: the dataset coordinates of
    the grid's lower-left corner (map coordinates = dataset coordinates - origin)."""

    blocked: np.ndarray
    cell: float
    origin: tuple[float, float] = (0.0, 0.0)


def _runs(edges: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(line, start, stop) of every maximal run of True along axis 1 of ``edges``."""
    padded = np.zeros((edges.shape[0], edges.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = edges
    step = np.diff(padded, axis=1)
    line, start = np.nonzero(step == 1)
    _, stop = np.nonzero(step == -1)  # row-major order: the k-th stop ends the k-th start
    return line, start, stop


def occupancy_walls(blocked: np.ndarray, cell: float, limits: ReadLimits = LOCAL_LIMITS) -> np.ndarray:
    """(W, 4) walls along the blocked/free boundaries of ``blocked[iy, ix]``, merged."""
    grid = np.asarray(blocked, dtype=bool)
    padded = np.zeros((grid.shape[0] + 2, grid.shape[1] + 2), dtype=bool)
    padded[1:-1, 1:-1] = grid
    horizontal = padded[1:, 1:-1] != padded[:-1, 1:-1]  # (ny + 1, nx): edge y = r, x in [c, c+1]
    vertical = padded[1:-1, 1:] != padded[1:-1, :-1]  # (ny, nx + 1): edge x = c, y in [r, r+1]
    count = len(_runs(horizontal)[0]) + len(_runs(vertical.T)[0])
    if count > limits.walls:
        raise LimitExceeded("walls", "walls", f"the grid's outline needs {count} walls, more than {limits.walls}: "
                                              "use coarser cells")
    y, x0, x1 = _runs(horizontal)
    x, y0, y1 = _runs(vertical.T)
    walls = np.concatenate([np.stack([x0, y, x1, y], 1), np.stack([x, y0, x, y1], 1)]).astype(np.float64)
    return walls * cell


def from_occupancy(
    blocked: np.ndarray | OccupancyGrid,
    cell: float | None = None,
    name: str = "occupancy",
    site_grid: tuple[int, int] = (25, 25),
    limits: ReadLimits = LOCAL_LIMITS,
) -> FloorPlan:
    """A floor plan from a boolean grid ``blocked[iy, ix]`` with square cells of ``cell`` map
    units (or an ``OccupancyGrid``, its cell by default): walls along the blocked/free
    boundaries, merged into straight runs; ``site_grid`` (nx, ny) candidate sites."""
    if isinstance(blocked, OccupancyGrid):
        cell = blocked.cell if cell is None else cell
        blocked = blocked.blocked
    if cell is None or isinstance(cell, bool) or not isinstance(cell, (int, float)):
        raise BeaconLabError("cell", "the cell size must be a number")
    if not (math.isfinite(cell) and cell > 0):
        raise BeaconLabError("cell", f"must be a positive finite number, got {cell}")
    grid = np.asarray(blocked)
    if grid.ndim != 2 or grid.size == 0:
        raise BeaconLabError("blocked", f"must be a non-empty 2-D array, got shape {grid.shape}")
    if grid.dtype != bool and not np.isin(grid, (0, 1)).all():
        raise BeaconLabError("blocked", "must be boolean (or 0 / 1)")
    if grid.size > limits.grid_cells:
        raise LimitExceeded("blocked", "grid_cells", f"at most {limits.grid_cells} cells, got {grid.size}")
    ny, nx = grid.shape
    width, height = nx * float(cell), ny * float(cell)
    if max(width, height) > MAX_EXTENT:
        raise BeaconLabError("cell", f"the map would be {width:g} x {height:g}, more than {MAX_EXTENT:g}")
    sx, sy = site_grid
    _check_grid(sx, sy, "site_grid")
    return FloorPlan(
        name=name,
        width=width,
        height=height,
        walls=occupancy_walls(grid.astype(bool), float(cell), limits),
        sites=grid_sites(width, height, sx, sy),
        site_grid=(sx, sy),
    )


# a JSON number, and the '[x, y]' pair of two (a regular expression, not a JSON parser: a
# line of 100,000 '[' is a refusal, not a recursion)
_NUM = r"\s*(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?)\s*"
_PAIR = re.compile(rf"\s*\[{_NUM},{_NUM}\]\s*")
_HEADER = re.compile(rf"\s*\[\s*\[{_NUM},{_NUM}\]\s*,\s*\[{_NUM},{_NUM}\]\s*\]\s*")


def _finite(values: tuple[str, ...], token: str, where: str) -> list[float]:
    numbers = [float(v) for v in values]
    if not all(math.isfinite(v) for v in numbers):
        raise BeaconLabError(where, f"expected finite numbers, got {token[:80]!r}")
    return numbers


def _pair(token: str, where: str) -> list[float]:
    match = _PAIR.fullmatch(token)
    if match is None:
        raise BeaconLabError(where, f"expected '[x, y]', got {token[:80]!r}")
    return _finite(match.groups(), token, where)


def read_occ(source: str | Path, blocked_value: int = 1, limits: ReadLimits = LOCAL_LIMITS) -> OccupancyGrid:
    """Read a ``.occ`` occupancy grid (a file's path, or its text when it contains a newline;
    see the module for the format and why 1 is read as blocked). Errors name the line. The
    header's cell count is worked out in floating point and bounded (``grid_cells``) before
    any array is made or any other line read."""
    if blocked_value not in (0, 1) or isinstance(blocked_value, bool):
        raise BeaconLabError("blocked_value", "must be 0 or 1")
    if isinstance(source, str) and "\n" in source:
        text = source
    else:
        text, _ = read_capped(source, "occ", MAX_OCC_CHARS, text=True)
    lines = [(n, ln.strip()) for n, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines:
        raise BeaconLabError("occ", "empty file: expected the header '[[xmin, ymin], [xmax, ymax]]::cell'")
    number, header = lines[0]
    box, sep, cell_text = header.rpartition("::")
    match = _HEADER.fullmatch(box) if sep else None
    try:
        cell = float(cell_text)
    except ValueError:
        cell = math.nan
    if match is None:
        raise BeaconLabError(f"line {number}", "expected the header '[[xmin, ymin], [xmax, ymax]]::cell'")
    xmin, ymin, xmax, ymax = _finite(match.groups(), box, f"line {number}")
    if not (math.isfinite(cell) and cell > 0):
        raise BeaconLabError(f"line {number}", f"the cell size must be a positive number, got {cell_text!r}")
    if xmax < xmin or ymax < ymin:
        raise BeaconLabError(f"line {number}", "the limits need xmax >= xmin and ymax >= ymin")
    spans = ((xmax - xmin) / cell, (ymax - ymin) / cell)  # floats: 1e300 / 1e-300 is inf, not an error
    if not all(math.isfinite(v) and v < limits.grid_cells for v in spans) or \
            (math.ceil(spans[0] - _ON_POINT) + 1) * (math.ceil(spans[1] - _ON_POINT) + 1) > limits.grid_cells:
        raise LimitExceeded(f"line {number}", "grid_cells", f"the limits and cell size give more than "
                                                            f"{limits.grid_cells} cells")
    nx = math.ceil(spans[0] - _ON_POINT) + 1
    ny = math.ceil(spans[1] - _ON_POINT) + 1
    if len(lines) - 1 != nx * ny:
        raise BeaconLabError(
            "occ", f"the limits and cell size give {nx} x {ny} = {nx * ny} cells, the file has {len(lines) - 1}"
        )
    values = np.full((ny, nx), -1, dtype=np.int8)
    for number, line in lines[1:]:
        point, sep, value = line.rpartition("::")
        if not sep or value.strip() not in ("0", "1"):
            raise BeaconLabError(f"line {number}", "expected '[x, y]::0' or '[x, y]::1'")
        x, y = _pair(point, f"line {number}")
        fx, fy = (x - xmin) / cell, (y - ymin) / cell
        if not (-1 < fx < nx and -1 < fy < ny):  # (an inf would not round)
            raise BeaconLabError(
                f"line {number}", f"[{x:g}, {y:g}] is not a grid point of the header's limits and cell"
            )
        ix, iy = round(fx), round(fy)
        if abs(fx - ix) > _ON_POINT or abs(fy - iy) > _ON_POINT or not (0 <= ix < nx and 0 <= iy < ny):
            raise BeaconLabError(
                f"line {number}", f"[{x:g}, {y:g}] is not a grid point of the header's limits and cell"
            )
        if values[iy, ix] >= 0:
            raise BeaconLabError(f"line {number}", f"[{x:g}, {y:g}] is listed twice")
        values[iy, ix] = int(value)
    return OccupancyGrid(blocked=values == blocked_value, cell=cell, origin=(xmin - cell / 2, ymin - cell / 2))
