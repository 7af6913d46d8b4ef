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

``from_dxf`` reads CAD drawings (ASCII DXF, any version) with ``ezdxf``: LINE, LWPOLYLINE and
2-D / 3-D POLYLINE entities of the model space on the chosen layers (all by default; layer
names are case-insensitive, as in CAD) become walls, one per straight piece; a closed
polyline's closing segment is a wall and a bulge (an arc) becomes ``curve_segments`` chords.
Z is dropped. A DXF drawing has no page size: the map is the rectangle ``bounds`` (xmin, ymin,
xmax, ymax) of the drawing, by default the walls' bounding box, moved to (0, 0) and times
``scale``; the DXF y axis (pointing up) is kept. Other entities (text, blocks, hatches) are
not read.
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path
from xml.etree import ElementTree
from xml.etree.ElementTree import ParseError

import numpy as np
import svgelements

from beaconlib.errors import BeaconLabError, LimitExceeded
from beaconlib.limits import LOCAL_LIMITS, ReadLimits
from beaconlib.sim.files import read_capped
from beaconlib.sim.maps import NBP_SCALE, FloorPlan, _check_grid, grid_sites

MAX_SVG_CHARS = 20_000_000
MAX_DXF_BYTES = 20_000_000
MAX_CURVE_SEGMENTS = 64
DXF_ENTITIES = ("LINE", "LWPOLYLINE", "POLYLINE")
Wall = tuple[float, float, float, float]


def _read(source: str | Path) -> tuple[str, str | None]:
    """(text, file stem or None): a str starting with '<' is the drawing itself."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return source, None
    return read_capped(source, "svg", MAX_SVG_CHARS, text=True, neither="SVG text")


_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_SHAPES = {"line", "rect", "circle", "ellipse"}  # a few points each, whatever their attributes
_HREFS = ("href", "{http://www.w3.org/1999/xlink}href")


def _tag(element) -> str:
    tag = element.tag if isinstance(element.tag, str) else ""
    return tag.rsplit("}", 1)[-1]


def _own_points(element) -> int:
    """The points an element draws by itself: its path data's or polyline's numbers / 2."""
    numbers = sum(len(_NUMBER.findall(element.get(key, ""))) for key in ("d", "points"))
    return numbers // 2 + (4 if _tag(element) in _SHAPES else 0)


def svg_cost(text: str, limits: ReadLimits = LOCAL_LIMITS) -> tuple[int, int, int]:
    """(elements, points, depth) of the drawing with every ``<use>`` expanded, counted on
    the XML tree (expat, no geometry) before ``svgelements`` reads it: a ``LimitExceeded``
    past ``svg_elements``, ``svg_vertices`` or ``svg_depth``, a ``BeaconLabError`` for a
    ``<use>`` that refers to itself, directly or through others. Iterative and memoised on
    each element: linear in the tree, however the uses nest (a use tree that doubles at each
    level is counted, not expanded)."""
    try:
        root = ElementTree.fromstring(text)
    except ParseError as exc:
        raise BeaconLabError("svg", f"not well-formed XML ({exc})") from None
    ids = {}
    for element in root.iter():
        if element.get("id") is not None:
            ids.setdefault(element.get("id"), element)
    cap = max(limits.svg_elements, limits.svg_vertices, limits.svg_depth) + 1  # counts saturate here
    done: dict[int, tuple[int, int, int]] = {}
    open_: set[int] = set()
    stack = [(root, False)]
    while stack:
        element, ready = stack.pop()
        key = id(element)
        deps = list(element)
        if _tag(element) == "use":
            href = next((element.get(h) for h in _HREFS if element.get(h) is not None), "")
            target = ids.get(href[1:]) if href.startswith("#") else None
            if target is not None:
                deps.append(target)
        if not ready:
            if key in done:
                continue
            open_.add(key)
            stack.append((element, True))
            for dep in deps:
                if id(dep) in open_:
                    raise BeaconLabError("svg", f"<use> refers to an element that contains it (the {_tag(dep)} "
                                                f"{dep.get('id')!r}): the drawing would never end")
                if id(dep) not in done:
                    stack.append((dep, False))
            continue
        open_.discard(key)
        counts = [done[id(dep)] for dep in deps]
        done[key] = (
            min(cap, 1 + sum(c[0] for c in counts)),
            min(cap, _own_points(element) + sum(c[1] for c in counts)),
            min(cap, 1 + max((c[2] for c in counts), default=0)),
        )
    elements, points, depth = done[id(root)]
    for count, limit, what in ((elements, "svg_elements", "elements"), (points, "svg_vertices", "path points"),
                               (depth, "svg_depth", "levels of nesting")):
        bound = getattr(limits, limit)
        if count > bound:
            raise LimitExceeded("svg", limit, f"the drawing has more than {bound:,} {what}, every <use> expanded")
    return elements, points, depth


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
    limits: ReadLimits = LOCAL_LIMITS,
) -> FloorPlan:
    """A floor plan from an SVG drawing (its text, or a file's path): every shape's outline
    becomes walls (see the module), the ``<svg>`` width x height the map size, both times
    ``scale`` (default 1/1000, the NBP text maps' scale); ``site_grid`` (nx, ny) candidate
    sites as in the NBP maps. Errors name the element (its id, or its kind and order); the
    drawing's cost is counted first (``svg_cost``), and any error ``svgelements`` raises on
    it is a ``BeaconLabError``."""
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
    svg_cost(text, limits)
    try:
        svg = svgelements.SVG.parse(io.StringIO(text), reify=True)
    except ParseError as exc:
        raise BeaconLabError("svg", f"not well-formed XML ({exc})") from None
    except Exception as exc:  # on hostile drawings svgelements raises IndexError (a NaN in a
        # transform), RecursionError, ValueError, ...: any of them means "not a drawing we can read"
        raise BeaconLabError("svg", f"the drawing cannot be read ({_reason(exc)})") from None
    if not isinstance(svg, svgelements.SVG):
        raise BeaconLabError("svg", "no <svg> element")
    has_size = svg.values.get("width") is not None and svg.values.get("height") is not None
    if not has_size and svg.viewbox is None:
        raise BeaconLabError("svg", "the <svg> element needs a width and height (or a viewBox): the map size")
    try:
        return _svg_plan(svg, name, scale, site_grid, curve_segments, limits)
    except BeaconLabError:
        raise
    except Exception as exc:  # svgelements' geometry on hostile values (see above)
        raise BeaconLabError("svg", f"the drawing cannot be read ({_reason(exc)})") from None


def _reason(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:200] if text else type(exc).__name__


def _svg_plan(svg, name: str, scale: float, site_grid: tuple[int, int], curve_segments: int,
              limits: ReadLimits) -> FloorPlan:
    width, height = float(svg.width) * scale, float(svg.height) * scale

    walls: list[tuple[float, float, float, float]] = []
    owners: list[str] = []
    tol = 1e-9 * max(float(svg.width), float(svg.height), 1e-300)
    for index, element in enumerate(e for e in svg.elements() if isinstance(e, svgelements.Shape)):
        label = _label(element, index)
        try:
            segments = svgelements.Path(element).segments(transformed=True)
        except Exception:  # ValueError, TypeError, ZeroDivisionError, IndexError on hostile values
            raise BeaconLabError("svg", f"{label}: geometry cannot be read") from None
        for segment in segments:
            for wall in _pieces(segment, curve_segments):
                if math.hypot(wall[2] - wall[0], wall[3] - wall[1]) <= tol:
                    continue
                walls.append(wall)
                owners.append(label)
                if len(walls) > limits.walls:
                    raise LimitExceeded("walls", "walls", f"the drawing has more than {limits.walls} walls")
    if not walls:
        raise BeaconLabError(
            "svg", "the drawing has no walls: no path, line, polyline, polygon or rect of non-zero length"
        )
    drawing = f"({float(svg.width):g} x {float(svg.height):g})"
    return _plan(name, (width, height), np.array(walls, dtype=np.float64) * scale, site_grid,
                 lambda bad: (f"svg {owners[bad]}", walls[bad], f"lies outside the drawing {drawing}"))


def _plan(name: str, size: tuple[float, float], walls: np.ndarray, site_grid: tuple[int, int],
          blame) -> FloorPlan:
    """The plan, a wall it refuses named by ``blame(index)``: (field, drawing's wall, where)."""
    nx, ny = site_grid
    try:
        return FloorPlan(name=name, width=size[0], height=size[1], walls=walls,
                         sites=grid_sites(size[0], size[1], nx, ny), site_grid=(nx, ny))
    except BeaconLabError as exc:
        if not exc.field.startswith("walls."):
            raise
        field, wall, where = blame(int(exc.field.split(".")[1]))
        ends = ", ".join(f"{v:g}" for v in wall)
        raise BeaconLabError(
            field, f"wall ({ends}) {'has zero length' if 'zero length' in exc.message else where}"
        ) from None


def _dxf_bytes(source: str | Path | bytes) -> tuple[bytes, str | None]:
    """(contents, file stem or None): bytes, or a str with a newline, are the drawing itself."""
    if isinstance(source, bytes):
        return source, None
    if isinstance(source, str) and "\n" in source:
        return source.encode("utf-8"), None
    return read_capped(source, "dxf", MAX_DXF_BYTES, neither="DXF text")


def dxf_cost(text: str, limits: ReadLimits = LOCAL_LIMITS) -> tuple[int, int]:
    """(entities, points) of a DXF text, counted on its group codes before ``ezdxf`` reads
    it: every ``0`` group (an entity, a table entry, a section mark) and every ``10`` group
    (a line's start, a polyline's vertex, ...); a ``LimitExceeded`` past ``dxf_entities`` or
    ``dxf_vertices``. One pass over the lines, stopping at the first count past its bound."""
    entities = points = 0
    lines = iter(io.StringIO(text))
    for code in lines:
        next(lines, None)  # the group's value
        code = code.strip()
        if code == "0":
            entities += 1
            if entities > limits.dxf_entities:
                raise LimitExceeded(
                    "dxf", "dxf_entities", f"the drawing has more than {limits.dxf_entities:,} entities"
                )
        elif code == "10":
            points += 1
            if points > limits.dxf_vertices:
                raise LimitExceeded("dxf", "dxf_vertices", f"the drawing has more than {limits.dxf_vertices:,} points")
    return entities, points


def _dxf_document(data: bytes, limits: ReadLimits = LOCAL_LIMITS):
    """The parsed drawing: UTF-8 text, or text in the encoding its $DWGCODEPAGE names."""
    if len(data) > MAX_DXF_BYTES:
        raise BeaconLabError("dxf", f"larger than {MAX_DXF_BYTES} bytes")
    if data.startswith(b"AutoCAD Binary DXF"):
        raise BeaconLabError("dxf", "a binary DXF: save the drawing as ASCII DXF")
    # ezdxf loads here, with the first drawing, not with the package: it is 0.4 CPU-s of every
    # service and CLI start, and most never read a DXF
    import ezdxf
    from ezdxf.filemanagement import dxf_stream_info

    try:
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            text = data.decode(dxf_stream_info(io.StringIO(data.decode("latin-1"))).encoding)
    except Exception as exc:  # an encoding ezdxf names but Python has not, ...
        raise BeaconLabError("dxf", f"not a readable DXF drawing ({_reason(exc)})") from None
    dxf_cost(text, limits)
    try:
        return ezdxf.read(io.StringIO(text))
    except Exception as exc:  # on hostile bytes ezdxf raises DXFError, ValueError,
        # IndexError, StopIteration, ... (found by fuzzing): any of them means "not a DXF we can read"
        reason = str(exc).splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise BeaconLabError("dxf", f"not a readable DXF drawing ({reason})") from None


def _dxf_pieces(entity, curve_segments: int) -> list[Wall]:
    """The straight walls (drawing units, z dropped) of one LINE, LWPOLYLINE or POLYLINE."""
    if entity.dxftype() == "LINE":
        parts = [entity]
    elif entity.dxftype() == "POLYLINE" and not (entity.is_2d_polyline or entity.is_3d_polyline):
        return []  # polyface and polygon meshes are surfaces, not walls
    else:
        parts = list(entity.virtual_entities())  # LINEs and ARCs (bulges), in world coordinates
    walls = []
    for part in parts:
        if part.dxftype() == "ARC":
            points = list(part.vertices(part.angles(curve_segments + 1)))
        elif part.dxftype() == "LINE":
            points = [part.dxf.start, part.dxf.end]
        else:
            continue
        walls.extend((a.x, a.y, b.x, b.y) for a, b in zip(points[:-1], points[1:], strict=True))
    return walls


def _check_bounds(bounds) -> tuple[float, float, float, float]:
    if not (isinstance(bounds, (tuple, list)) and len(bounds) == 4 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in bounds)):
        raise BeaconLabError("bounds", "must be four finite numbers (xmin, ymin, xmax, ymax)")
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    if not (xmax > xmin and ymax > ymin):
        raise BeaconLabError(
            "bounds", f"xmax > xmin and ymax > ymin are needed, got {xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}"
        )
    return xmin, ymin, xmax, ymax


def from_dxf(
    source: str | Path | bytes,
    name: str | None = None,
    scale: float = 1.0,
    layers: list[str] | tuple[str, ...] | None = None,
    bounds: tuple[float, float, float, float] | None = None,
    site_grid: tuple[int, int] = (25, 25),
    curve_segments: int = 8,
    limits: ReadLimits = LOCAL_LIMITS,
) -> FloorPlan:
    """A floor plan from a DXF drawing (a file's path, or its contents as bytes or as text):
    the LINE, LWPOLYLINE and POLYLINE entities on ``layers`` (None: all) become walls (see
    the module); the map is the drawing's rectangle ``bounds`` (xmin, ymin, xmax, ymax; by
    default the walls' bounding box) moved to (0, 0), times ``scale`` (map units per drawing
    unit); ``site_grid`` (nx, ny) candidate sites. Errors name the entity (type and handle); the
    drawing's cost is counted first (``dxf_cost``)."""
    data, stem = _dxf_bytes(source)
    name = name or stem or "drawing"
    if not (isinstance(scale, (int, float)) and not isinstance(scale, bool) and math.isfinite(scale) and scale > 0):
        raise BeaconLabError("scale", "must be a positive finite number")
    if not (isinstance(curve_segments, int) and 1 <= curve_segments <= MAX_CURVE_SEGMENTS):
        raise BeaconLabError("curve_segments", f"must be an integer in [1, {MAX_CURVE_SEGMENTS}]")
    if layers is not None and (isinstance(layers, str) or not layers or not all(
            isinstance(layer, str) and layer for layer in layers)):
        raise BeaconLabError("layers", "must be a non-empty list of layer names")
    box = None if bounds is None else _check_bounds(bounds)
    nx, ny = site_grid
    _check_grid(nx, ny, "site_grid")
    doc = _dxf_document(data, limits)
    modelspace = list(doc.modelspace())
    known = {layer.dxf.name.lower(): layer.dxf.name for layer in doc.layers}
    known.update({e.dxf.layer.lower(): e.dxf.layer for e in modelspace if e.dxf.hasattr("layer")})
    chosen = None if layers is None else {layer.lower() for layer in layers}
    unknown = sorted(set() if chosen is None else chosen - set(known))
    if unknown:
        raise BeaconLabError(
            "layers", f"no layer {unknown[0]!r} in the drawing (its layers: {', '.join(sorted(known.values()))[:300]})"
        )

    walls: list[Wall] = []
    owners: list[str] = []
    for entity in modelspace:
        if entity.dxftype() not in DXF_ENTITIES or (chosen is not None and entity.dxf.layer.lower() not in chosen):
            continue
        label = f"{entity.dxftype()} {entity.dxf.handle}"
        try:
            pieces = _dxf_pieces(entity, curve_segments)
        except Exception:  # DXFError, ValueError, TypeError, IndexError, ZeroDivisionError, ... on hostile values
            raise BeaconLabError(f"dxf {label}", "geometry cannot be read") from None
        for wall in pieces:
            if not all(math.isfinite(v) for v in wall):
                raise BeaconLabError(f"dxf {label}", "coordinates must be finite numbers")
            if wall[0] == wall[2] and wall[1] == wall[3]:
                continue
            walls.append(wall)
            owners.append(label)
            if len(walls) > limits.walls:
                raise LimitExceeded("walls", "walls", f"the drawing has more than {limits.walls} walls")
    if not walls:
        where = "the drawing" if layers is None else f"layer{'s' if len(layers) > 1 else ''} {', '.join(layers)}"
        raise BeaconLabError("dxf" if layers is None else "layers",
                             f"no LINE, LWPOLYLINE or POLYLINE of non-zero length on {where}")
    raw = np.array(walls, dtype=np.float64)
    if box is None:
        box = (raw[:, [0, 2]].min(), raw[:, [1, 3]].min(), raw[:, [0, 2]].max(), raw[:, [1, 3]].max())
        if box[2] <= box[0] or box[3] <= box[1]:
            raise BeaconLabError("bounds", "the walls lie on one line: give the map's bounds")
    xmin, ymin, xmax, ymax = box
    length = np.hypot(raw[:, 2] - raw[:, 0], raw[:, 3] - raw[:, 1])
    keep = length > 1e-9 * max(xmax - xmin, ymax - ymin)  # as from_svg: zero-length pieces dropped
    if not keep.any():
        raise BeaconLabError("dxf", "every wall has zero length at the drawing's extent")
    walls, owners = (
        [w for w, k in zip(walls, keep, strict=True) if k],
        [o for o, k in zip(owners, keep, strict=True) if k],
    )
    size = ((xmax - xmin) * scale, (ymax - ymin) * scale)
    shifted = (raw[keep] - np.array([xmin, ymin, xmin, ymin])) * scale
    return _plan(
        name,
        size,
        shifted,
        site_grid,
        lambda bad: (
            f"dxf {owners[bad]}",
            walls[bad],
            f"lies outside the bounds ({xmin:g}, {ymin:g}, {xmax:g}, {ymax:g})",
        ),
    )
