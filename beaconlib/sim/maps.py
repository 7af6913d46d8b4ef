"""Floor plans: walls, bounds and candidate beacon sites.

Formats: the NBP text format (line 1 ``width height``, line 2 ``nx ny`` candidate grid,
then one wall ``x1 y1 x2 y2`` per line, coordinates divided by 1000 as the reference code
does) and JSON (``{"name", "width", "height", "walls": [[x1,y1,x2,y2], ...],
"sites": {"nx": 25, "ny": 25} | [[x, y], ...]}``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from beaconlib import interrupt
from beaconlib.errors import BeaconLabError, LimitExceeded
from beaconlib.limits import LOCAL_LIMITS, MAX_WALLS, ReadLimits

BUILTIN_MAPS = ("map1", "map2", "map3")
MAX_SITES = 10_000
MAX_EXTENT = 1e6
NBP_SCALE = 1.0 / 1000.0
_SNAP_CHUNK_ELEMENTS = 4_000_000  # (points x sites) per chunk of the nearest-site search


def grid_sites(width: float, height: float, nx: int, ny: int) -> np.ndarray:
    """Interior grid of the reference code: ``linspace(0, w, nx+2)[1:-1]`` x likewise,
    index ``iy * nx + ix``."""
    xs = np.linspace(0.0, width, nx + 2)[1:-1]
    ys = np.linspace(0.0, height, ny + 2)[1:-1]
    gx, gy = np.meshgrid(xs, ys)  # (ny, nx): row iy, column ix
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """A validated floor plan. ``walls`` is (W, 4), ``sites`` is (L, 2), in map units."""

    name: str
    width: float
    height: float
    walls: np.ndarray
    sites: np.ndarray
    site_grid: tuple[int, int] | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        walls = np.asarray(self.walls, dtype=np.float64).reshape(-1, 4)
        sites = np.asarray(self.sites, dtype=np.float64).reshape(-1, 2)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "sites", sites)
        _validate(self)
        walls.setflags(write=False)
        sites.setflags(write=False)

    @property
    def num_sites(self) -> int:
        return len(self.sites)

    def to_dict(self) -> dict:
        sites: dict | list
        if self.site_grid is not None:
            sites = {"nx": self.site_grid[0], "ny": self.site_grid[1]}
        else:
            sites = self.sites.tolist()
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "walls": self.walls.tolist(),
            "sites": sites,
        }

    def save_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    def snap(self, points: np.ndarray) -> np.ndarray:
        """Index of the nearest candidate site for each point."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        rows = max(1, _SNAP_CHUNK_ELEMENTS // self.num_sites)
        out = np.empty(len(points), dtype=np.int64)
        for start in range(0, len(points), rows):  # rows are independent: chunks change nothing
            interrupt.check()
            d2 = ((points[start : start + rows, None, :] - self.sites[None, :, :]) ** 2).sum(-1)
            out[start : start + rows] = d2.argmin(axis=1)
        return out


def lattice_shape(width: float, height: float, step: float, offset: float | None = None) -> tuple[int, int]:
    """(nx, ny) of the regular lattice ``offset + k * step`` (default offset step / 2) that
    fits in a width x height map: the receiver grids of training, evaluation and kNN."""
    x0 = step / 2 if offset is None else offset

    def count(extent: float) -> int:
        span = (extent - x0) / step
        return int(np.floor(span + 1e-9)) + 1 if span > -1 else 0  # (a huge offset: none, no overflow)

    return count(width), count(height)


def _validate(plan: FloorPlan) -> None:
    for name, value in (("width", plan.width), ("height", plan.height)):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise BeaconLabError(name, "must be a finite number")
        if value <= 0 or value > MAX_EXTENT:
            raise BeaconLabError(name, f"must be in (0, {MAX_EXTENT:g}], got {value}")
    walls, sites = plan.walls, plan.sites
    if len(walls) > MAX_WALLS:
        raise BeaconLabError("walls", f"at most {MAX_WALLS} walls, got {len(walls)}")
    if not np.isfinite(walls).all():
        bad = int(np.argwhere(~np.isfinite(walls))[0][0])
        raise BeaconLabError(f"walls.{bad}", "coordinates must be finite numbers")
    tol = 1e-9 * max(plan.width, plan.height)
    outside = (
        (walls[:, [0, 2]] < -tol).any(1)
        | (walls[:, [0, 2]] > plan.width + tol).any(1)
        | (walls[:, [1, 3]] < -tol).any(1)
        | (walls[:, [1, 3]] > plan.height + tol).any(1)
    )
    if outside.any():
        bad = int(np.argmax(outside))
        raise BeaconLabError(f"walls.{bad}", f"wall {walls[bad].tolist()} lies outside the map bounds")
    length = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
    if (length <= tol).any():
        bad = int(np.argmax(length <= tol))
        raise BeaconLabError(f"walls.{bad}", "wall has zero length")
    if len(sites) == 0:
        raise BeaconLabError("sites", "the map needs at least one candidate beacon site")
    if len(sites) > MAX_SITES:
        raise BeaconLabError("sites", f"at most {MAX_SITES} sites, got {len(sites)}")
    if not np.isfinite(sites).all():
        bad = int(np.argwhere(~np.isfinite(sites))[0][0])
        raise BeaconLabError(f"sites.{bad}", "coordinates must be finite numbers")
    out = (
        (sites[:, 0] < -tol)
        | (sites[:, 0] > plan.width + tol)
        | (sites[:, 1] < -tol)
        | (sites[:, 1] > plan.height + tol)
    )
    if out.any():
        bad = int(np.argmax(out))
        raise BeaconLabError(f"sites.{bad}", f"site {sites[bad].tolist()} lies outside the map")


def _number(token: str, where: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise BeaconLabError(where, f"not a number: {token!r}") from None
    if not math.isfinite(value):
        raise BeaconLabError(where, f"must be finite, got {token!r}")
    return value


def parse_nbp(text: str, name: str = "map", scale: float = NBP_SCALE,
              limits: ReadLimits = LOCAL_LIMITS) -> FloorPlan:
    """Parse the NBP text format (coordinates multiplied by ``scale``). Errors name the
    file's line (blank lines counted) and give the file's own coordinates."""
    lines = [(number, ln.split()) for number, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if len(lines) < 2:
        raise BeaconLabError("text", "NBP map needs a size line and a site-grid line")
    (size_line, size), (grid_line, grid) = lines[0], lines[1]
    if len(size) != 2:
        raise BeaconLabError(f"line {size_line}", "expected 'width height'")
    if len(grid) != 2:
        raise BeaconLabError(f"line {grid_line}", "expected 'nx ny' (candidate site grid)")
    width, height = (_number(t, f"line {size_line}") * scale for t in size)
    try:
        nx, ny = (int(t) for t in grid)
    except ValueError:
        raise BeaconLabError(f"line {grid_line}", "site grid must be two integers") from None
    _check_grid(nx, ny, f"line {grid_line}")
    if len(lines) - 2 > limits.walls:
        raise LimitExceeded("walls", "walls", f"at most {limits.walls} walls, got {len(lines) - 2}")
    walls = []
    for number, toks in lines[2:]:
        if len(toks) != 4:
            raise BeaconLabError(f"line {number}", "a wall needs four numbers 'x1 y1 x2 y2'")
        walls.append([_number(t, f"line {number}") * scale for t in toks])
    try:
        return FloorPlan(
            name=name,
            width=width,
            height=height,
            walls=np.array(walls, dtype=np.float64).reshape(-1, 4),
            sites=grid_sites(width, height, nx, ny),
            site_grid=(nx, ny),
        )
    except BeaconLabError as exc:
        if not exc.field.startswith("walls."):
            raise
        number, toks = lines[2 + int(exc.field.split(".")[1])]
        problem = "has zero length" if "zero length" in exc.message else f"lies outside the {' x '.join(size)} map"
        raise BeaconLabError(f"line {number}", f"wall '{' '.join(toks)}' {problem}") from None


def _check_grid(nx, ny, where: str) -> None:
    for axis, n in (("nx", nx), ("ny", ny)):
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise BeaconLabError(f"{where}.{axis}" if where else axis, "must be a positive integer")
    if nx * ny > MAX_SITES:
        raise BeaconLabError(where or "sites", f"at most {MAX_SITES} sites, got {nx * ny}")


def from_dict(data: dict, limits: ReadLimits = LOCAL_LIMITS) -> FloorPlan:
    """Build a plan from the JSON format (numbers are numbers: ``true`` is no coordinate)."""
    if not isinstance(data, dict):
        raise BeaconLabError("", "map JSON must be an object")
    unknown = set(data) - {"name", "width", "height", "walls", "sites"}
    if unknown:
        raise BeaconLabError(sorted(unknown)[0], "unknown field")
    for key in ("width", "height", "walls", "sites"):
        if key not in data:
            raise BeaconLabError(key, "field required")
    width, height = data["width"], data["height"]
    for key, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BeaconLabError(key, "must be a number")
    walls = data["walls"]
    if not isinstance(walls, list):
        raise BeaconLabError("walls", "must be a list of [x1, y1, x2, y2]")
    if len(walls) > limits.walls:
        raise LimitExceeded("walls", "walls", f"at most {limits.walls} walls, got {len(walls)}")
    for i, w in enumerate(walls):
        if not isinstance(w, list) or len(w) != 4 or not all(_is_number(v) for v in w):
            raise BeaconLabError(f"walls.{i}", "must be four numbers [x1, y1, x2, y2]")
    sites_spec = data["sites"]
    grid = None
    if isinstance(sites_spec, dict):
        extra = set(sites_spec) - {"nx", "ny"}
        if extra or not {"nx", "ny"} <= set(sites_spec):
            raise BeaconLabError("sites", "grid form is {'nx': int, 'ny': int}")
        nx, ny = sites_spec["nx"], sites_spec["ny"]
        _check_grid(nx, ny, "sites")
        sites = grid_sites(float(width), float(height), nx, ny)
        grid = (nx, ny)
    elif isinstance(sites_spec, list):
        if len(sites_spec) > MAX_SITES:
            raise BeaconLabError("sites", f"at most {MAX_SITES} sites, got {len(sites_spec)}")
        for i, s in enumerate(sites_spec):
            if not isinstance(s, list) or len(s) != 2 or not all(_is_number(v) for v in s):
                raise BeaconLabError(f"sites.{i}", "must be two numbers [x, y]")
        sites = np.array(sites_spec, dtype=np.float64).reshape(-1, 2)
    else:
        raise BeaconLabError("sites", "must be {'nx', 'ny'} or a list of [x, y]")
    name = data.get("name", "map")
    if not isinstance(name, str) or not name or len(name) > 200:
        raise BeaconLabError("name", "must be a non-empty string of at most 200 characters")
    return FloorPlan(
        name=name,
        width=float(width),
        height=float(height),
        walls=np.array(walls, dtype=np.float64).reshape(-1, 4),
        sites=sites,
        site_grid=grid,
    )


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def load_map(name_or_path: str | Path) -> FloorPlan:
    """A built-in map (``map1``, ``map2``, ``map3``) or a ``.json`` / NBP ``.txt`` file."""
    key = str(name_or_path)
    if key in BUILTIN_MAPS:
        return _builtin(key)
    path = Path(key)
    if not path.is_file():
        raise BeaconLabError(
            "map", f"{key!r} is neither a built-in map ({', '.join(BUILTIN_MAPS)}) nor a file"
        )
    try:
        text = path.read_text()
        if path.suffix.lower() != ".json":
            return parse_nbp(text, name=path.stem)
        data = json.loads(text)
        if isinstance(data, dict):
            data.setdefault("name", path.stem)
        return from_dict(data)
    except json.JSONDecodeError as exc:
        raise BeaconLabError("map", f"{path}: invalid JSON ({exc.msg}, line {exc.lineno})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BeaconLabError("map", f"{path}: cannot be read ({type(exc).__name__})") from None
    except BeaconLabError as exc:  # the file's own line or field, after the file's name
        raise BeaconLabError(
            "map", f"{path} {exc.field}: {exc.message}" if exc.field else f"{path}: {exc.message}"
        ) from None


_BUILTIN_CACHE: dict[str, FloorPlan] = {}


def _builtin(name: str) -> FloorPlan:
    if name not in _BUILTIN_CACHE:
        text = resources.files("beaconlib.data").joinpath(f"{name}.txt").read_text()
        _BUILTIN_CACHE[name] = parse_nbp(text, name=name)
    return _BUILTIN_CACHE[name]


# a map file's format from its name's ending: the CLI's and the pages' uploads alike
MAP_FORMAT_OF_SUFFIX = {".txt": "nbp", ".nbp": "nbp", ".json": "json", ".svg": "svg", ".dxf": "dxf", ".occ": "occ",
                        ".png": "png"}


def map_format_of(filename: str | None) -> str | None:
    """The map format a file's name ends with (``plan.SVG`` -> ``svg``), None if none does."""
    if not filename or "." not in filename:
        return None
    return MAP_FORMAT_OF_SUFFIX.get("." + filename.rsplit(".", 1)[1].lower())
