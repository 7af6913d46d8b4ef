from __future__ import annotations

import logging
import math
from typing import Annotated, Literal

from fastapi import APIRouter, File, Path, Query, Response, UploadFile
from sqlalchemy import func, select

from beaconlib import (
    BeaconLabError,
    FloorPlan,
    LimitExceeded,
    ReadLimits,
    from_dict,
    from_dxf,
    from_occupancy,
    from_png,
    from_svg,
    parse_nbp,
    picture_like,
    read_occ,
)
from service import crud
from service.api import links
from service.api.deps import DatabaseDep, Offset, SessionDep, SettingsDep, UploadSlot
from service.api.views import map_out, map_summary
from service.auth import ReadAccess, SubmitAccess
from service.edge import StrictRoute
from service.errors import Invalid, PayloadTooLarge
from service.models import MapRecord
from service.schemas import MAP_NAME_PATTERN, MapIn, MapOut, MapSummary, Page

log = logging.getLogger("beacon.service")
router = APIRouter(prefix="/maps", tags=["maps"], route_class=StrictRoute)
MapRef = Annotated[str, Path(max_length=200, description="a map's name, or its id (digits)")]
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


def _invalid(exc: BeaconLabError, prefix: list[str], loc: tuple | None = None) -> Invalid:
    """A 422 at ``prefix`` + the error's ``loc`` (or ``loc``): empty parts left out, a
    part's spaces as underscores ("wall 3" -> "wall_3")."""
    parts = exc.loc if loc is None else loc
    return Invalid.at([*prefix, *[p.replace(" ", "_") if isinstance(p, str) else p for p in parts if p != ""]],
                      exc.message)


@router.post("", status_code=201, response_model=MapOut, summary="Create a map from the JSON map format",
             responses={**links.MAP, **links.SUBMIT, **links.errors((409, "a map with this name exists"),
                                                                    (413, "more walls than BEACON_LIMITS__WALLS")),
                        **links.BODY})
def create_map(body: MapIn, session: SessionDep, settings: SettingsDep, _: SubmitAccess):
    """A floor plan: its size, walls (segments ``[x1, y1, x2, y2]``) and candidate beacon
    sites (``[[x, y], ...]`` or a grid ``{"nx", "ny"}``), checked before it is stored. Names are unique
    and never all digits (``/maps/{ref}`` takes a name or an id)."""
    try:
        plan = from_dict(body.model_dump(), limits=settings.limits)
    except LimitExceeded as exc:
        raise PayloadTooLarge.over(["body", *exc.loc], exc.message, exc.limit) from None
    except BeaconLabError as exc:
        raise _invalid(exc, ["body"]) from None
    return map_out(crud.create_map(session, plan=plan))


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
    return _invalid(exc, ["body", "file"], loc)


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
        grid = read_occ(text if "\n" in text else text + "\n", blocked_value=given.get("blocked_value", 1), limits=limits)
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


@router.post("/upload", status_code=201, response_model=MapOut,
             dependencies=[UploadSlot],
             summary="Create a map from a file: NBP text, SVG or DXF drawing, occupancy grid, PNG mask",
             responses={**links.SUBMIT, **links.errors((409, "a map with this name exists"), 408,
                                                       (413, "the file is larger than 5 MB (NBP) or 8 MB (the "
                                                             "others), would cost more than a BEACON_LIMITS__* "
                                                             "bound (ctx.limit names it), or the body is larger "
                                                             "than BEACON_MAX_BODY_BYTES"),
                                                       422, (503, "BEACON_MAX_CONCURRENT_UPLOADS uploads are "
                                                                  "being read: retry after Retry-After seconds"))})
def upload_map(
    db: DatabaseDep, settings: SettingsDep, _: SubmitAccess, file: Annotated[UploadFile, File()],
    name: Annotated[str, Query(min_length=1, max_length=200, pattern=MAP_NAME_PATTERN)],
    format: Annotated[Format, Query(description="the file's format")] = "nbp",
    scale: Annotated[float | None, Query(gt=0, allow_inf_nan=False, description=(
        "map units per drawing unit (svg: default 1/1000, dxf: 1), per grid unit (occ: 1) or per pixel "
        "(png: required)"))] = None,
    nx: Annotated[int | None, Query(ge=1, le=10_000, description="candidate-site grid columns (default 25)")] = None,
    ny: Annotated[int | None, Query(ge=1, le=10_000, description="candidate-site grid rows (default 25)")] = None,
    curve_segments: Annotated[int | None, Query(ge=1, le=64, description="chords per curve (svg, dxf)")] = None,
    layers: Annotated[list[str] | None, Query(max_length=100, description=(
        "dxf: the layers whose entities are walls, repeated (default: all)"))] = None,
    bounds: Annotated[str | None, Query(max_length=200, description=(
        "dxf: the map's rectangle 'xmin,ymin,xmax,ymax' in drawing units (default: the walls' bounding box)"))] = None,
    blocked_value: Annotated[int | None, Query(ge=0, le=1, description="occ: the value of blocked cells, 0 or 1 (default 1)")] = None,
    blocked: Annotated[Literal["dark", "light"] | None, Query(description="png: which pixels are walls (default dark)")] = None,
    threshold: Annotated[int | None, Query(ge=1, le=255, description="png: grey level between dark and light (default 128)")] = None,
    y_up: Annotated[bool | None, Query(description="png: the bottom row is y = 0 (default: the top row)")] = None,
):
    """A map from a file (multipart ``file``) stored under ``name``, read as ``format``: ``nbp``
    (the NBP code's text, up to 5 MB; the default), ``svg`` or ``dxf`` (drawings: every shape,
    or LINE / LWPOLYLINE / POLYLINE on ``layers``), ``occ`` (an occupancy grid) or ``png`` (a
    mask); the last four up to 8 MB, with the options above (an option another format takes is
    a 422). The map is what the library's reader gives (``parse_nbp``, ``from_svg``,
    ``from_dxf``, ``read_occ`` + ``from_occupancy``, ``from_png``); a file it refuses is a 422
    naming the place (``["body", "file", ...]``), a bad option one naming it (``["query", ...]``).
    The file is read with no transaction open (in the thread pool), the map written in one
    short transaction after."""
    options = {"scale": scale, "nx": nx, "ny": ny, "curve_segments": curve_segments, "layers": layers,
               "bounds": bounds, "blocked_value": blocked_value, "blocked": blocked, "threshold": threshold,
               "y_up": y_up}
    foreign = [k for k, v in options.items() if v is not None and k not in OPTIONS[format]]
    if foreign:
        raise Invalid.at(["query", foreign[0]], f"does not apply to format {format!r}")
    limit = MAX_NBP_BYTES if format == "nbp" else MAX_DRAWING_BYTES
    data = file.file.read(limit + 1)  # sync endpoint: runs in the thread pool
    if len(data) > limit:
        raise PayloadTooLarge(f"map file larger than {limit // (1024 * 1024)} MB")
    try:
        plan = _read_plan(format, data, name, options, settings.limits)
    except BeaconLabError as exc:
        refused = _invalid(exc, ["body", "file"]) if format == "nbp" else _file_error(exc, format)
        if isinstance(exc, LimitExceeded):  # the file would cost more than a bound allows: a 413 at the place
            raise PayloadTooLarge.over(refused.errors[0]["loc"], exc.message, exc.limit) from None
        raise refused from None
    except Invalid:  # an option _read_plan itself refused
        raise
    except Exception as exc:  # a reader's own failure on a hostile file is the file's fault, never a 500
        log.warning("the %s reader raised %s on an upload", format, type(exc).__name__)
        raise Invalid.at(["body", "file"], f"not a readable {format} file ({type(exc).__name__})") from None
    with db.session() as session:  # committed before the response (a 2xx is durable)
        return map_out(crud.create_map(session, plan=plan))


@router.get("", response_model=Page[MapSummary], summary="List maps",
            responses={**links.READ, **links.PARAMETERS})
def list_maps(session: SessionDep, _: ReadAccess, limit: Annotated[int, Query(ge=1, le=500)] = 100,
              offset: Offset = 0):
    """Maps by id, built-in ones included, as summaries (no walls or sites): ``limit`` up to
    500 (default 100) from ``offset``; ``next_offset`` is null on the last page."""
    total = session.scalar(select(func.count()).select_from(MapRecord))
    rows = session.scalars(select(MapRecord).order_by(MapRecord.id).limit(limit).offset(offset)).all()
    return Page[MapSummary].of([map_summary(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{ref}", response_model=MapOut, summary="Get a map",
            responses={**links.READ, **links.errors((404, "no map with this name or id")), **links.PARAMETERS})
def get_map(ref: MapRef, session: SessionDep, _: ReadAccess):
    """A map, by name or id, with its walls and sites."""
    return map_out(crud.resolve_map(session, ref=ref))


@router.delete("/{ref}", status_code=204, summary="Delete a map",
               responses={**links.SUBMIT, **links.errors((404, "no map with this name or id"),
                                                         (409, "a built-in map, or a map that runs use")),
                          **links.PARAMETERS})
def delete_map(ref: MapRef, session: SessionDep, _: SubmitAccess):
    """Delete a map no run uses (built-in maps stay). A new map may take its name."""
    crud.delete_map(session, ref=ref)
    return Response(status_code=204)
