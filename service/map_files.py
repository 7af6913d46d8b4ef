"""A map file as an upload brings it (NBP text, SVG or DXF drawings, occupancy grids, PNG
masks), read by the library's readers with the service's limits, each refusal a 422 (or a
413 for a bound) at its place: the options at ``["query", option]``, the file at
``["body", "file", place in the file]``. For the API's upload and the maps page alike."""

from __future__ import annotations

import logging
import math
from typing import Literal

from beaconlib import (
    BeaconLabError,
    FloorPlan,
    LimitExceeded,
    ReadLimits,
    from_dxf,
    from_occupancy,
    from_png,
    from_svg,
    parse_nbp,
    picture_like,
    read_occ,
)
from service.errors import Invalid, PayloadTooLarge

log = logging.getLogger("beacon.service")
MAX_NBP_BYTES = 5 * 1024 * 1024
MAX_DRAWING_BYTES = 8 * 1024 * 1024  # SVG, DXF, .occ and PNG files (the body limit is 10 MB by default)
Format = Literal["nbp", "svg", "dxf", "occ", "png"]
# the options each format takes (query parameters beyond format and name)
OPTIONS: dict[str, set[str]] = {
    "nbp": set(),
    "svg": {"scale", "nx", "ny", "curve_segments"},
    "dxf": {"scale", "nx", "ny", "curve_segments", "layers", "bounds"},
    "occ": {"scale", "nx", "ny", "blocked_value"},
    "png": {"scale", "nx", "ny", "blocked", "threshold", "y_up"},
}
# library fields that are the request's options (the rest are places in the file)
QUERY_FIELDS = {"scale": "scale", "cell": "scale", "layers": "layers", "bounds": "bounds", "blocked": "blocked",
                "threshold": "threshold", "blocked_value": "blocked_value", "curve_segments": "curve_segments",
                "site_grid": "nx", "site_grid.nx": "nx", "site_grid.ny": "ny"}


def invalid_at(exc: BeaconLabError, prefix: list[str], loc: tuple | None = None) -> Invalid:
    """A 422 at ``prefix`` + the error's ``loc`` (or ``loc``): empty parts left out, a
    part's spaces as underscores ("wall 3" -> "wall_3")."""
    parts = exc.loc if loc is None else loc
    return Invalid.at([*prefix, *[p.replace(" ", "_") if isinstance(p, str) else p for p in parts if p != ""]],
                      exc.message)


def _file_error(exc: BeaconLabError, fmt: str) -> Invalid:
    """A refused drawing or grid: an option's error at ["query", option], the file's at
    ["body", "file", place in the file]."""
    if exc.field in QUERY_FIELDS:
        return Invalid.at(["query", QUERY_FIELDS[exc.field]], exc.message)
    loc = exc.loc
    first = loc[0] if loc and isinstance(loc[0], str) else None
    # "svg path 3" names a place in the file; "svg" alone, the file as a whole
    if first is not None and (loc == (fmt,) or first.startswith(f"{fmt} ")):
        loc = (first[len(fmt) + 1:], *loc[1:])
    return invalid_at(exc, ["body", "file"], loc)


def _bounds(text: str) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise Invalid.at(["query", "bounds"], "expected four numbers 'xmin,ymin,xmax,ymax' (drawing units)")
    return values


def _read_plan(fmt: str, data: bytes, name: str, options: dict, limits: ReadLimits) -> FloorPlan:
    """The map the library reader gives for the file in ``fmt`` (options already checked)."""
    if fmt == "nbp":
        return parse_nbp(data.decode("utf-8", errors="replace"), name=name, limits=limits)
    site_grid = (options.get("nx") or 25, options.get("ny") or 25)
    given = {k: v for k, v in options.items() if v is not None and k not in ("nx", "ny")} | {"limits": limits}
    if fmt == "svg":
        text = data.decode("utf-8", errors="replace").lstrip("\ufeff")
        if not text.lstrip().startswith("<"):  # from_svg would read any other string as a path
            raise BeaconLabError("svg", "not an SVG drawing: expected XML text starting with '<'")
        return from_svg(text, name=name, site_grid=site_grid, **given)
    if fmt == "dxf":
        if "bounds" in given:
            given["bounds"] = _bounds(given["bounds"])
        return from_dxf(data, name=name, site_grid=site_grid, **given)
    if fmt == "occ":
        text = data.decode("utf-8", errors="replace")
        grid = read_occ(
            text if "\n" in text else text + "\n", blocked_value=given.get("blocked_value", 1), limits=limits
        )
        return _not_a_picture(from_occupancy(grid, cell=grid.cell * given.get("scale", 1.0), name=name,
                                             site_grid=site_grid, limits=limits))
    if "scale" not in given:
        raise Invalid.at(["query", "scale"], "a PNG mask needs scale: map units per pixel")
    return _not_a_picture(from_png(data, name=name, site_grid=site_grid, **given))


def _not_a_picture(plan: FloorPlan) -> FloorPlan:
    """A traced raster plan, refused (422 at the file) when it looks like a picture."""
    why = picture_like(plan)
    if why is not None:
        raise Invalid.at(["body", "file"], why)
    return plan


def read_map_file(file, name: str, format: str, options: dict, limits: ReadLimits) -> FloorPlan:
    """The plan in an uploaded ``file`` (an object with ``.file``, as FastAPI's UploadFile),
    read as ``format`` with ``options`` (each checked to be one the format takes): the
    size capped before reading, the readers' refusals at their places, a reader's own crash
    on a hostile file a 422 (never a 500). Runs in the caller's thread, no transaction open."""
    foreign = [k for k, v in options.items() if v is not None and k not in OPTIONS[format]]
    if foreign:
        raise Invalid.at(["query", foreign[0]], f"does not apply to format {format!r}")
    limit = MAX_NBP_BYTES if format == "nbp" else MAX_DRAWING_BYTES
    data = file.file.read(limit + 1)  # sync endpoint: runs in the thread pool
    if len(data) > limit:
        raise PayloadTooLarge(f"map file larger than {limit // (1024 * 1024)} MB")
    try:
        plan = _read_plan(format, data, name, options, limits)
    except BeaconLabError as exc:
        refused = invalid_at(exc, ["body", "file"]) if format == "nbp" else _file_error(exc, format)
        if isinstance(exc, LimitExceeded):  # the file would cost more than a bound allows: a 413 at the place
            raise PayloadTooLarge.over(refused.errors[0]["loc"], exc.message, exc.limit) from None
        raise refused from None
    except Invalid:  # an option _read_plan itself refused
        raise
    except Exception as exc:  # a reader's own failure on a hostile file is the file's fault, never a 500
        log.warning("the %s reader raised %s on an upload", format, type(exc).__name__)
        raise Invalid.at(["body", "file"], f"not a readable {format} file ({type(exc).__name__})") from None
    return plan
