from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Path, Query, Response, UploadFile
from sqlalchemy import func, select

from beaconlib import BeaconLabError, from_dict, parse_nbp
from service import crud
from service.api import links
from service.api.deps import Offset, SessionDep
from service.api.views import map_out, map_summary
from service.auth import ReadAccess, SubmitAccess
from service.edge import StrictRoute
from service.errors import Invalid, PayloadTooLarge
from service.models import MapRecord
from service.schemas import MAP_NAME_PATTERN, MapIn, MapOut, MapSummary, Page

router = APIRouter(prefix="/maps", tags=["maps"], route_class=StrictRoute)
MapRef = Annotated[str, Path(max_length=200, description="a map's name, or its id (digits)")]
MAX_NBP_BYTES = 5 * 1024 * 1024


def _invalid(exc: BeaconLabError, prefix: list[str]) -> Invalid:
    return Invalid.at([*prefix, *[p for p in exc.field.replace(" ", "_").split(".") if p]], exc.message)


@router.post("", status_code=201, response_model=MapOut, summary="Create a map from the JSON map format",
             responses={**links.MAP, **links.SUBMIT, **links.errors((409, "a map with this name exists")),
                        **links.BODY})
def create_map(body: MapIn, session: SessionDep, _: SubmitAccess):
    """A floor plan: its size, walls (segments ``[x1, y1, x2, y2]``) and candidate beacon
    sites (``[[x, y], ...]`` or a grid ``{"nx", "ny"}``), checked before it is stored. Names are unique
    and never all digits (``/maps/{ref}`` takes a name or an id)."""
    try:
        plan = from_dict(body.model_dump())
    except BeaconLabError as exc:
        raise _invalid(exc, ["body"]) from None
    return map_out(crud.create_map(session, plan=plan))


@router.post("/upload", status_code=201, response_model=MapOut, summary="Create a map from an NBP text file",
             responses={**links.SUBMIT, **links.errors((409, "a map with this name exists"), 408,
                                                       (413, "the file is larger than 5 MB, or the body "
                                                             "than BEACON_MAX_BODY_BYTES"), 422)})
def upload_map(session: SessionDep, _: SubmitAccess, file: Annotated[UploadFile, File()],
                     name: Annotated[str, Query(min_length=1, max_length=200, pattern=MAP_NAME_PATTERN)]):
    """The map file of the original NBP code (multipart ``file``, UTF-8 text, up to 5 MB),
    stored under ``name``; a line it cannot read is a 422 naming it."""
    data = file.file.read(MAX_NBP_BYTES + 1)  # sync endpoint: runs in the thread pool
    if len(data) > MAX_NBP_BYTES:
        raise PayloadTooLarge("map file larger than 5 MB")
    try:
        plan = parse_nbp(data.decode("utf-8", errors="replace"), name=name)
    except BeaconLabError as exc:
        raise _invalid(exc, ["body", "file"]) from None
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
