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


@router.post("", status_code=201, response_model=MapOut, responses=links.MAP)
def create_map(body: MapIn, session: SessionDep, _: SubmitAccess):
    try:
        plan = from_dict(body.model_dump())
    except BeaconLabError as exc:
        raise _invalid(exc, ["body"]) from None
    return map_out(crud.create_map(session, plan=plan))


@router.post("/upload", status_code=201, response_model=MapOut, summary="Create a map from an NBP text file")
def upload_map(session: SessionDep, _: SubmitAccess, file: Annotated[UploadFile, File()],
                     name: Annotated[str, Query(min_length=1, max_length=200, pattern=MAP_NAME_PATTERN)]):
    data = file.file.read(MAX_NBP_BYTES + 1)  # sync endpoint: runs in the thread pool
    if len(data) > MAX_NBP_BYTES:
        raise PayloadTooLarge("map file larger than 5 MB")
    try:
        plan = parse_nbp(data.decode("utf-8", errors="replace"), name=name)
    except BeaconLabError as exc:
        raise _invalid(exc, ["body", "file"]) from None
    return map_out(crud.create_map(session, plan=plan))


@router.get("", response_model=Page[MapSummary])
def list_maps(session: SessionDep, _: ReadAccess, limit: Annotated[int, Query(ge=1, le=500)] = 100,
              offset: Offset = 0):
    total = session.scalar(select(func.count()).select_from(MapRecord))
    rows = session.scalars(select(MapRecord).order_by(MapRecord.id).limit(limit).offset(offset)).all()
    return Page[MapSummary].of([map_summary(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{ref}", response_model=MapOut)
def get_map(ref: MapRef, session: SessionDep, _: ReadAccess):
    return map_out(crud.resolve_map(session, ref=ref))


@router.delete("/{ref}", status_code=204)
def delete_map(ref: MapRef, session: SessionDep, _: SubmitAccess):
    crud.delete_map(session, ref=ref)
    return Response(status_code=204)
