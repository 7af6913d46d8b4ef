from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import FileResponse

from beaconlib import JobState
from service import actions, metric_points, queries, sheets
from service.api import links
from service.api.deps import DbId, Offset, SessionDep, StoreDep, Text
from service.api.views import artifact_out, run_out, run_summary
from service.artifacts import listed, trusted
from service.auth import AdminAccess, ReadAccess, SubmitAccess
from service.edge import StrictRoute
from service.errors import NotFound
from service.models import MAX_ID
from service.params import ChannelFilter, ListLimit
from service.schemas import ArtifactOut, Page, RunOut, RunSummary

router = APIRouter(prefix="/runs", tags=["runs"], route_class=StrictRoute)


OrderBy = Literal["metrics.rmse", "-metrics.rmse", "metrics.max_error", "-metrics.max_error",
                  "metrics.num_beacons", "-metrics.num_beacons", "created_at", "-created_at", "id", "-id"]


@router.get("", response_model=Page[RunSummary], summary="List runs",
            responses={**links.READ, **links.errors((404, "no map with the name or id given as map")),
                       **links.PARAMETERS})
def list_runs(
    session: SessionDep, _: ReadAccess,
    experiment_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None, map: Text = None, kind: Text = None,
    method: Text = None, state: JobState | None = None,
    channels: ChannelFilter = None, propagation: Text = None,
    order_by: OrderBy = "id", limit: ListLimit = 50,
    offset: Offset = 0,
):
    """Run summaries, filtered by ``experiment_id``, ``map`` (a name or an id), ``kind``,
    ``method``, ``state``, ``channels`` and ``propagation``, ordered by ``order_by`` (a leading
    ``-`` for descending; runs without the metric come last), ``limit`` up to 500 (default 50)
    from ``offset``."""
    filters = {"experiment_id": experiment_id, "map": map, "kind": kind, "method": method, "state": state,
               "channels": channels, "propagation": propagation}
    rows, total = queries.runs.page(session, filters=filters, order_by=order_by, limit=limit, offset=offset)
    return Page[RunSummary].of([run_summary(*row) for row in rows], total=total, offset=offset, limit=limit)


@router.get("/{run_id}", response_model=RunOut, summary="Get a run",
            responses={**links.RUN, **links.READ, **links.errors((404, "no such run")), **links.PARAMETERS})
def get_run(run_id: DbId, session: SessionDep, scopes: ReadAccess):
    """The run: spec, state, progress, metrics, the first line of its error. Who ran it
    (``worker``) is shown to submit and admin tokens only."""
    return run_out(*queries.runs.get(session, run_id=run_id), show_worker=trusted(scopes))


@router.delete("/{run_id}", status_code=204, summary="Delete a run (admin)",
               responses={**links.ADMIN, **links.errors((404, "no such run")), **links.PARAMETERS})
def delete_run(run_id: DbId, session: SessionDep, _: AdminAccess):
    """Delete a run, its job, metrics and files, for an operator removing a result no reader
    should see (a test run, an outlier on the leaderboard). A worker holding the job loses
    its lease. Admin tokens only."""
    actions.delete_run(session, run_id)
    return Response(status_code=204)


@router.get("/{run_id}/placement", summary="A run's beacon placement",
            responses={**links.READ, **links.errors((404, "no such run, or it has no placement yet")),
                       **links.PARAMETERS})
def get_placement(run_id: DbId, session: SessionDep, _: ReadAccess):
    """The placement the run found, ``{channels, beacons}``, once it has finished with one."""
    run, _job, _name = queries.runs.get(session, run_id=run_id)
    if run.placement is None:
        raise NotFound("this run has no placement (yet)")
    return run.placement


@router.get("/{run_id}/error-map", summary="A run's localization error map",
            responses={200: {"content": {"image/png": {}}}, **links.READ,
                       **links.errors((404, "no such run, or it has no error map yet"),
                                      (409, "the stored error map cannot be drawn on its map")),
                       **links.PARAMETERS})
def get_error_map(run_id: DbId, request: Request, session: SessionDep, store: StoreDep, _: ReadAccess,
                  format: Literal["json", "png"] = "json",
                  scale_max: Annotated[float | None, Query(gt=0, le=1e9, allow_inf_nan=False, description=(
                      "png: the colour scale's top in map units, to give the pictures of a comparison one "
                      "scale (default: this run's 99th percentile)"))] = None,
                  title: Annotated[str | None, Query(min_length=1, max_length=200, description=(
                      "png: a line above the picture, e.g. the run, method and RMSE"))] = None):
    """The per-point RMSE grid (``format=json``), or a PNG of it drawn over the floor plan with
    the beacons (``format=png``; drawn once per run, finish and options, then cached). A
    survey run's PNG shows its test points coloured by the best method's error in metres,
    with the transmitters, from the run's ``result.json`` (``scale_max`` and ``title`` apply to
    localization pictures)."""
    if format == "json":
        run, _job, _name = queries.runs.get(session, run_id=run_id)
        if run.error_map is None:
            raise NotFound("this run has no error map (yet)")
        return run.error_map
    png = sheets.error_map_picture(session, store, request.app.state.pictures, run_id, scale_max, title)
    return Response(png, media_type="image/png")


def survey_section(session, store, run_id: int) -> dict | None:
    """The ``survey`` section of a run's stored ``result.json`` (None without one)."""
    return sheets.result_section(session, store, run_id, "survey")


@router.get("/{run_id}/install-sheet", summary="A run's install sheet: the beacons to mount",
            responses={200: {"content": {"text/csv": {}, "image/png": {}}}, **links.READ,
                       **links.errors((404, "no such run, or it has no placement yet"),
                                      (409, "the stored placement cannot be drawn on its map")),
                       **links.PARAMETERS})
def get_install_sheet(run_id: DbId, request: Request, session: SessionDep, store: StoreDep, _: ReadAccess,
                      format: Literal["csv", "png"] = "csv"):
    """The run's placement as the list a person mounts beacons from: one row a beacon,
    numbered, with x and y in the plan's units, the channel and, for an optimized placement,
    whether it was already mounted and what it gains (``format=csv``); or the plan with
    numbered markers by channel, a legend and a scale bar (``format=png``, drawn once)."""
    sheet = sheets.install_sheet(session, store, request.app.state.pictures, run_id, format)
    disposition = {"Content-Disposition": f'attachment; filename="{sheet.filename}"'} if format == "csv" else {}
    return Response(sheet.body, media_type=sheet.media_type, headers=disposition)


@router.get("/{run_id}/placement-report", summary="What a run's placement answers: design, front, failures",
            responses={**links.READ, **links.errors((404, "no such run, or it has no result yet")),
                       **links.PARAMETERS})
def get_placement_report(run_id: DbId, session: SessionDep, store: StoreDep, _: ReadAccess):
    """From the run's ``result.json``: ``design`` (an optimized placement's objective, its
    trace, the count-against-accuracy front, what each added beacon gains) and
    ``failures`` (each beacon failed in turn: the localizer's RMSE and the bound), each null
    where the run has none, with the placement metrics (``crlb_bound``, ``chance_rmse``,
    ``failure_*``)."""
    return sheets.placement_report(session, store, run_id)


@router.get("/{run_id}/history", summary="A run's metric series",
            responses={**links.READ, **links.errors((404, "no such run")), **links.PARAMETERS})
def get_history(run_id: DbId, session: SessionDep, _: ReadAccess,
                name: Annotated[list[Annotated[str, Query(max_length=100)]] | None, Query(max_length=50)] = None,
                max_points: Annotated[int, Query(ge=2, le=100_000)] = 1000):
    """The metrics the worker reported, one series per name (``name`` repeated to choose some),
    each thinned to ``max_points`` (default 1000) keeping the last point."""
    queries.runs.get(session, run_id=run_id)
    return metric_points.history(session, run_id=run_id, names=name, max_points=max_points)


@router.get("/{run_id}/artifacts", response_model=list[ArtifactOut], summary="List a run's files",
            responses={**links.READ, **links.errors((404, "no such run")), **links.PARAMETERS})
def list_artifacts(run_id: DbId, session: SessionDep, scopes: ReadAccess):
    """The run's files; checkpoints and tracebacks are listed to submit and admin tokens only."""
    queries.runs.get(session, run_id=run_id)
    return [artifact_out(a) for a in queries.artifacts.of_run(session, run_id=run_id)
            if listed(a.name, scopes)]


@router.get("/{run_id}/artifacts/{name}", summary="Download a file of a run",
            responses={200: {"description": "the file, as the content type it was stored with"}, **links.READ,
                       **links.errors((403, "a worker token, or a private file (checkpoint.pt, traceback.txt) "
                                            "asked for without an admin token"),
                                      (404, "the run has no file of this name"),
                                      (422, "a parameter is invalid, or the name is not an artifact name"))})
def download_artifact(run_id: DbId, name: str, session: SessionDep, store: StoreDep, scopes: ReadAccess):
    """Download a file of the run. ``checkpoint.pt`` and ``traceback.txt`` need an admin token."""
    path, content_type = actions.artifact_file(session, store, run_id, name, scopes)
    return FileResponse(path, media_type=content_type, filename=name)


@router.post("/{run_id}/cancel", response_model=RunOut, summary="Cancel a run",
             responses={**links.SUBMIT, **links.errors((404, "no such run"), (409, "the run has already finished")),
                        **links.PARAMETERS})
def cancel_run(run_id: DbId, session: SessionDep, _: SubmitAccess):
    """A queued run is cancelled at once; a running one once its worker sees the request (its
    next heartbeat answers ``cancel_requested``) and stops, or its lease expires."""
    actions.cancel_run(session, run_id)
    return run_out(*queries.runs.get(session, run_id=run_id), show_worker=True)


@router.post("/{run_id}/retry", response_model=RunOut, summary="Retry a failed or cancelled run",
             responses={**links.SUBMIT,
                        **links.errors((404, "no such run"), (409, "the run is not failed or cancelled")),
                        **links.PARAMETERS})
def retry_run(run_id: DbId, session: SessionDep, _: SubmitAccess):
    """Queue the run again with its attempts at 0. It starts clean: the checkpoint of an
    earlier attempt and the metric history are dropped."""
    actions.retry_run(session, run_id)
    return run_out(*queries.runs.get(session, run_id=run_id), show_worker=True)
