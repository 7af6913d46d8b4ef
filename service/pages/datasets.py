"""The survey datasets: their list and pictures."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query, Request
from fastapi.responses import HTMLResponse, Response

from beaconlib import (
    BeaconLabError,
    read_survey,
)
from service import queries, sheets
from service.errors import Conflict, NotFound
from service.models import DatasetRecord
from service.pages.common import PAGE_SIZE, _db, render, router
from service.pages.session import (
    reader,
)
from service.params import DbId
from service.render import (
    RenderError,
    survey_errors,
    survey_picture,
)


@router.get("/datasets", response_class=HTMLResponse)
def datasets_page(request: Request, page: Annotated[int, Query(ge=1, le=100_000)] = 1):
    viewer = reader(request)
    with _db(request) as session:
        # by id, as the API lists them and as the maps page lists maps
        records, total = queries.datasets.list_datasets(session, limit=PAGE_SIZE, offset=(page - 1) * PAGE_SIZE)
        scored = queries.datasets.scored_by(session, dataset_ids=[r.id for r in records])
        items = [{"id": r.id, "name": r.name, "format": r.format, "transmitters": r.transmitters, "points": r.points,
                  "groups": r.groups, "heard": r.heard_fraction, "scored_by": scored.get(r.id),
                  "box": (r.x_min, r.y_min, r.x_max, r.y_max), "created": getattr(r, "created_at", None)}
                 for r in records]
    return render(request, viewer, "datasets.html", datasets=items, total=total, page=page,
                  pages=max(1, -(-total // PAGE_SIZE)))


@router.get("/datasets/{dataset_id}/picture.png")
def dataset_picture(request: Request, dataset_id: DbId):
    """A dataset on its plan: the transmitters, and the points coloured by the error of its
    latest succeeded survey run (its test points; the others grey beneath), on that run's
    floor plan; without such a run, the points grey on a frame of their extent. Drawn by
    ``service.render.survey_picture`` once per dataset and run, then cached."""
    reader(request)
    store, pictures = request.app.state.store, request.app.state.pictures
    with _db(request) as session:
        record = session.get(DatasetRecord, dataset_id)
        if record is None:
            raise NotFound(f"dataset {dataset_id} not found")
        run_id = queries.datasets.scored_by(session, dataset_ids=[dataset_id]).get(dataset_id)
        run = queries.runs.finish_of(session, run_id=run_id) if run_id else None
        # what is drawn, not only the id: SQLite gives a deleted dataset's id to the next one
        key = ("dataset", dataset_id, record.name, record.points_sha256, record.transmitters_sha256, run_id,
               str(run.finished_at) if run else None)
        png = pictures.get(key)
        if png is not None:
            return Response(png, media_type="image/png")
        try:
            section = sheets.result_section(session, store, run_id, "survey") if run else None
        except RenderError:
            section = None
        plan = queries.maps.get(session, map_id=run.map_id) if section else None
        width, height = (plan.width, plan.height) if plan else queries.datasets.frame_size(record)
        walls = plan.walls if plan else []
        files = store.path(record.points_sha256), store.path(record.transmitters_sha256)
        title = f"{record.name}: {record.points} points, {record.transmitters} transmitters"
    try:
        survey = read_survey(*files, limits=request.app.state.settings.limits)
        try:
            scored = survey_errors(section) if section else None
        except RenderError:  # a result without the errors to draw: the points grey, as unscored
            scored = None
        if scored:
            method, points, errors, _ = scored
            png = survey_picture(width, height, walls, survey.transmitter_xy, points, errors=errors, method=method,
                                 others=survey.xy, title=f"{title}; errors of run {run_id}")
        else:
            png = survey_picture(width, height, walls, survey.transmitter_xy, survey.xy,
                                 title=f"{title}; no survey run has scored it yet")
    except RenderError as exc:
        raise Conflict(f"dataset {dataset_id} cannot be drawn: {exc}") from None
    except (BeaconLabError, OSError):  # the message would name the store's files
        raise Conflict(f"dataset {dataset_id} cannot be drawn: its stored files cannot be read") from None
    pictures.put(key, png)
    return Response(png, media_type="image/png")
