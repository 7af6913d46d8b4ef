"""The maps: their list with thumbnails, a plan's picture, the upload form."""

from __future__ import annotations

import math
import re
from contextlib import contextmanager
from typing import Annotated, Literal

from fastapi import File, Form, Query, Request, UploadFile
from fastapi.responses import HTMLResponse, Response

from beaconlib import (
    map_format_of,
)
from service import map_files, queries
from service.errors import Conflict, Invalid, NotFound, ServiceError
from service.pages.common import PAGE_SIZE, _db, render, router
from service.pages.session import (
    reader,
    submitter,
)
from service.params import DbId, upload_slot
from service.render import (
    THUMBNAIL_PIXELS,
    RenderError,
    image_size,
    plan_thumbnail_png,
)
from service.schemas import MAP_NAME_PATTERN


@router.get("/maps", response_class=HTMLResponse)
def maps_page(request: Request, page: Annotated[int, Query(ge=1, le=100_000)] = 1):
    viewer = reader(request)
    return _maps(request, viewer, page, errors={}, values={}, status_code=200, created=None)


def _maps(request, viewer, page, *, errors, values, status_code, created):
    with _db(request) as session:
        records, total = queries.maps.page(session, limit=PAGE_SIZE, offset=(page - 1) * PAGE_SIZE)
        items = [{"id": r.id, "name": r.name, "width": r.width, "height": r.height, "builtin": r.builtin,
                  "walls": r.walls, "sites": r.sites, "size": image_size(r.width, r.height, THUMBNAIL_PIXELS)}
                 for r in records]
    return render(request, viewer, "maps.html", status_code=status_code, maps=items, total=total, page=page,
                  pages=max(1, -(-total // PAGE_SIZE)), errors=errors, values=values, created=created,
                  formats=["auto", "nbp", "svg", "dxf", "png", "occ"])


PLAN_PIXELS = {"small": THUMBNAIL_PIXELS, "large": 800}  # the two sizes a plan's picture is drawn at


@router.get("/maps/{map_id}/plan.png")
def map_plan_picture(request: Request, map_id: DbId, size: Literal["small", "large"] = "small"):
    """A floor plan's walls as a picture (the maps page's thumbnails; a run page's plan
    where the map has more walls than a page embeds), drawn once per map and size (ids are
    never reused); a deleted map's is gone at once."""
    reader(request)
    pictures = request.app.state.pictures
    key = ("plan", map_id, PLAN_PIXELS[size])
    with _db(request) as session:
        if not queries.maps.exists(session, map_id=map_id):
            raise NotFound(f"map {map_id} not found")
        png = pictures.get(key)
        if png is None:
            record = queries.maps.get(session, map_id=map_id)
            try:
                png = plan_thumbnail_png(record.width, record.height, record.walls, pixels=PLAN_PIXELS[size])
            except RenderError as exc:
                raise Conflict(f"map {map_id}: {exc}") from None
            pictures.put(key, png)
    return Response(png, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})


UPLOAD_FIELDS = ("name", "format", "scale", "file")


@router.post("/maps", response_class=HTMLResponse)
def upload_map(request: Request, file: Annotated[UploadFile, File()],
               name: Annotated[str, Form(max_length=200)] = "", format: Annotated[str, Form(max_length=10)] = "auto",
               scale: Annotated[str, Form(max_length=50)] = "", csrf: Annotated[str, Form(max_length=200)] = ""):
    """A map file from a form, read as the API's upload reads it (``service.map_files``: the
    format from the file's name by default); each refusal is shown at its field."""
    viewer = submitter(request, csrf)
    values = {"name": name, "format": format, "scale": scale}
    errors: dict[str, str] = {}
    if format == "auto":  # from the file's name, as the CLI does
        found = map_format_of(file.filename)
        if found not in map_files.OPTIONS:
            errors["format"] = (f"no map format for the file {file.filename or '(no name)'!r}: choose one "
                                f"({', '.join(map_files.OPTIONS)})")
        format = found or format
    elif format not in map_files.OPTIONS:
        errors["format"] = f"auto or one of {', '.join(map_files.OPTIONS)}"
    try:
        scale_value = float(scale) if scale.strip() else None
        if scale_value is not None and not (math.isfinite(scale_value) and scale_value > 0):
            raise ValueError
    except ValueError:
        errors["scale"], scale_value = "a positive number (map units per drawing unit or pixel)", None
    if not re.fullmatch(MAP_NAME_PATTERN, name):
        errors["name"] = "letters, digits, '.', '_' or '-', starting with a letter or digit, not all digits"
    if not errors:
        try:
            # the API's upload: the file read with no transaction open, the map committed after
            with contextmanager(upload_slot)(request):  # the API's cap on uploads read at once
                plan = map_files.read_map_file(file, name, format, {"scale": scale_value},
                                               request.app.state.settings.limits)
            with _db(request) as session:  # committed before the page answers
                created = queries.maps.create(session, plan=plan).name
            return _maps(request, viewer, 1, errors={}, values={}, status_code=201, created=created)
        except Invalid as exc:
            for entry in exc.errors:
                loc = [str(p) for p in entry.get("loc", [])]
                where = next((p for p in loc if p in UPLOAD_FIELDS), "file")
                errors[where] = entry.get("msg", "refused") + (
                    f" (at {'.'.join(loc[2:])})" if where == "file" and len(loc) > 2 else "")
        except ServiceError as exc:
            errors["name" if exc.status == 409 else "file"] = str(exc.detail)
    return _maps(request, viewer, 1, errors=errors, values=values, status_code=422, created=None)
