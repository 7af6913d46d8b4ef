from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, File, Path, Query, Response, UploadFile

from beaconlib import (
    BeaconLabError,
    LimitExceeded,
    from_dict,
)
from service import queries
from service.api import links
from service.api.deps import DatabaseDep, Offset, SessionDep, SettingsDep, UploadSlot
from service.api.views import map_out, map_summary
from service.auth import ReadAccess, SubmitAccess
from service.edge import StrictRoute
from service.errors import PayloadTooLarge
from service.map_files import Format, invalid_at, read_map_file
from service.params import ListLimit
from service.schemas import MAP_NAME_PATTERN, MapIn, MapOut, MapSummary, Page

router = APIRouter(prefix="/maps", tags=["maps"], route_class=StrictRoute)
MapRef = Annotated[str, Path(max_length=200, description="a map's name, or its id (digits)")]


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
        raise invalid_at(exc, ["body"]) from None
    return map_out(queries.maps.create(session, plan=plan))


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
    db: DatabaseDep,
    settings: SettingsDep,
    _: SubmitAccess,
    file: Annotated[UploadFile, File()],
    name: Annotated[str, Query(min_length=1, max_length=200, pattern=MAP_NAME_PATTERN)],
    format: Annotated[Format, Query(description="the file's format")] = "nbp",
    scale: Annotated[
        float | None,
        Query(
            gt=0,
            allow_inf_nan=False,
            description=(
                "map units per drawing unit (svg: default 1/1000, dxf: 1), per grid unit (occ: 1) or per pixel "
                "(png: required)"
            ),
        ),
    ] = None,
    nx: Annotated[int | None, Query(ge=1, le=10_000, description="candidate-site grid columns (default 25)")] = None,
    ny: Annotated[int | None, Query(ge=1, le=10_000, description="candidate-site grid rows (default 25)")] = None,
    curve_segments: Annotated[int | None, Query(ge=1, le=64, description="chords per curve (svg, dxf)")] = None,
    layers: Annotated[
        list[str] | None,
        Query(max_length=100, description=("dxf: the layers whose entities are walls, repeated (default: all)")),
    ] = None,
    bounds: Annotated[
        str | None,
        Query(
            max_length=200,
            description=(
                "dxf: the map's rectangle 'xmin,ymin,xmax,ymax' in drawing units (default: the walls' bounding box)"
            ),
        ),
    ] = None,
    blocked_value: Annotated[
        int | None, Query(ge=0, le=1, description="occ: the value of blocked cells, 0 or 1 (default 1)")
    ] = None,
    blocked: Annotated[
        Literal["dark", "light"] | None, Query(description="png: which pixels are walls (default dark)")
    ] = None,
    threshold: Annotated[
        int | None, Query(ge=1, le=255, description="png: grey level between dark and light (default 128)")
    ] = None,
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
    plan = read_map_file(file, name, format, options, settings.limits)
    with db.session() as session:  # committed before the response (a 2xx is durable)
        return map_out(queries.maps.create(session, plan=plan))


@router.get("", response_model=Page[MapSummary], summary="List maps",
            responses={**links.READ, **links.PARAMETERS})
def list_maps(session: SessionDep, _: ReadAccess, limit: ListLimit = 100,
              offset: Offset = 0):
    """Maps by id, built-in ones included, as summaries (no walls or sites): ``limit`` up to
    500 (default 100) from ``offset``; ``next_offset`` is null on the last page."""
    rows, total = queries.maps.page(session, limit=limit, offset=offset)
    return Page[MapSummary].of([map_summary(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{ref}", response_model=MapOut, summary="Get a map",
            responses={**links.READ, **links.errors((404, "no map with this name or id")), **links.PARAMETERS})
def get_map(ref: MapRef, session: SessionDep, _: ReadAccess):
    """A map, by name or id, with its walls and sites."""
    return map_out(queries.maps.resolve(session, ref=ref))


@router.delete("/{ref}", status_code=204, summary="Delete a map",
               responses={**links.SUBMIT, **links.errors((404, "no map with this name or id"),
                                                         (409, "a built-in map, or a map that runs use")),
                          **links.PARAMETERS})
def delete_map(ref: MapRef, session: SessionDep, _: SubmitAccess):
    """Delete a map no run uses (built-in maps stay). A new map may take its name."""
    queries.maps.delete(session, ref=ref)
    return Response(status_code=204)
