"""Floor plans from SVG drawings, read with ``svgelements``.

The seed-000 authors drew their maps in Inkscape and converted each ``<path>``'s polyline to
walls, one per consecutive pair of points, with the ``<svg>`` width x height as the map size
(their text maps then divide by 1000, as ``maps.parse_nbp`` does). ``from_svg`` does the same
for every shape: paths (all commands, relative or absolute), lines, polylines, polygons,
rects, circles and ellipses, with every transform and the viewBox applied. A closed subpath's
closing segment is a wall; curves (arcs, Béziers) become ``curve_segments`` chords each;
zero-length pieces are dropped. Coordinates are the drawing's px (its user units when width
and height carry no unit; CSS units are converted at 96 px per inch), times ``scale``. The
SVG y axis points down and is kept as it is, as in the built-in maps.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from xml.etree.ElementTree import ParseError

import numpy as np
import svgelements

from beaconlib.errors import BeaconLabError
from beaconlib.sim.maps import MAX_WALLS, NBP_SCALE, FloorPlan, _check_grid, grid_sites

MAX_SVG_CHARS = 20_000_000
MAX_CURVE_SEGMENTS = 64


def _read(source: str | Path) -> tuple[str, str | None]:
    """(text, file stem or None): a str starting with '<' is the drawing itself."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return source, None
    path = Path(source)
    if not path.is_file():
        raise BeaconLabError("svg", f"{str(source)[:200]!r} is neither SVG text nor a file")
    if path.stat().st_size > MAX_SVG_CHARS:
        raise BeaconLabError("svg", f"{path}: larger than {MAX_SVG_CHARS} bytes")
    try:
        return path.read_text(), path.stem
    except (OSError, UnicodeDecodeError) as exc:
        raise BeaconLabError("svg", f"{path}: cannot be read ({type(exc).__name__})") from None


def _label(element, index: int) -> str:
    kind = type(element).__name__.lower().replace("simpleline", "line")
    return f"{kind} {element.id!r}" if element.id else f"{kind} #{index}"


def _pieces(segment, curve_segments: int) -> list[tuple[float, float, float, float]]:
    """The straight walls of one path segment (none for a move)."""
    if isinstance(segment, svgelements.Move) or segment.start is None or segment.end is None:
        return []
    if isinstance(segment, (svgelements.Line, svgelements.Close)):
        points = [segment.start, segment.end]
    else:  # Arc, CubicBezier, QuadraticBezier: chords
        points = [segment.point(t) for t in np.linspace(0.0, 1.0, curve_segments + 1)]
    return [(a.x, a.y, b.x, b.y) for a, b in zip(points[:-1], points[1:], strict=True)]


def from_svg(
    source: str | Path,
    name: str | None = None,
    scale: float = NBP_SCALE,
    site_grid: tuple[int, int] = (25, 25),
    curve_segments: int = 8,
) -> FloorPlan:
    """A floor plan from an SVG drawing (its text, or a file's path): every shape's outline
    becomes walls (see the module), the ``<svg>`` width x height the map size, both times
    ``scale`` (default 1/1000, the NBP text maps' scale); ``site_grid`` (nx, ny) candidate
    sites as in the NBP maps. Errors name the element (its id, or its kind and order)."""
    text, stem = _read(source)
    name = name or stem or "drawing"
    if len(text) > MAX_SVG_CHARS:
        raise BeaconLabError("svg", f"larger than {MAX_SVG_CHARS} characters")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise BeaconLabError("scale", "must be a positive finite number")
    if not (isinstance(curve_segments, int) and 1 <= curve_segments <= MAX_CURVE_SEGMENTS):
        raise BeaconLabError("curve_segments", f"must be an integer in [1, {MAX_CURVE_SEGMENTS}]")
    nx, ny = site_grid
    _check_grid(nx, ny, "site_grid")
    if "<!ENTITY" in text:  # no entity expansion, however the XML parser guards against it
        raise BeaconLabError("svg", "XML entity declarations are not accepted")
    try:
        svg = svgelements.SVG.parse(io.StringIO(text), reify=True)
    except ParseError as exc:
        raise BeaconLabError("svg", f"not well-formed XML ({exc})") from None
    if not isinstance(svg, svgelements.SVG):
        raise BeaconLabError("svg", "no <svg> element")
    has_size = svg.values.get("width") is not None and svg.values.get("height") is not None
    if not has_size and svg.viewbox is None:
        raise BeaconLabError("svg", "the <svg> element needs a width and height (or a viewBox): the map size")
    width, height = float(svg.width) * scale, float(svg.height) * scale

    walls: list[tuple[float, float, float, float]] = []
    owners: list[str] = []
    tol = 1e-9 * max(float(svg.width), float(svg.height), 1e-300)
    for index, element in enumerate(e for e in svg.elements() if isinstance(e, svgelements.Shape)):
        label = _label(element, index)
        try:
            segments = svgelements.Path(element).segments(transformed=True)
        except (ValueError, TypeError, ZeroDivisionError):
            raise BeaconLabError("svg", f"{label}: geometry cannot be read") from None
        for segment in segments:
            for wall in _pieces(segment, curve_segments):
                if math.hypot(wall[2] - wall[0], wall[3] - wall[1]) <= tol:
                    continue
                walls.append(wall)
                owners.append(label)
                if len(walls) > MAX_WALLS:
                    raise BeaconLabError("walls", f"the drawing has more than {MAX_WALLS} walls")
    if not walls:
        raise BeaconLabError("svg", "the drawing has no walls: no path, line, polyline, polygon or rect of non-zero length")
    try:
        return FloorPlan(
            name=name,
            width=width,
            height=height,
            walls=np.array(walls, dtype=np.float64) * scale,
            sites=grid_sites(width, height, nx, ny),
            site_grid=(nx, ny),
        )
    except BeaconLabError as exc:
        if not exc.field.startswith("walls."):
            raise
        bad = int(exc.field.split(".")[1])
        wall = ", ".join(f"{v:g}" for v in walls[bad])
        raise BeaconLabError(
            f"svg {owners[bad]}",
            f"wall ({wall}) {'has zero length' if 'zero length' in exc.message else 'lies outside the drawing'}"
            f" ({float(svg.width):g} x {float(svg.height):g})",
        ) from None
