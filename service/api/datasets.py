"""Survey datasets: upload (validated, stored as the generic CSV pair), list, get, download,
delete; and the worker's download of a claimed job's dataset (``worker_router``, under
``/worker/jobs/{job_id}``, proven by the job's lease token like the checkpoint download)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, File, Query, Request, Response, UploadFile
from fastapi import Path as PathParam
from fastapi.responses import FileResponse
from pydantic import StringConstraints

from beaconlib import dataset_ref, protocol
from service import queries, queue, survey_files
from service.api import links
from service.api.deps import (
    DatabaseDep,
    DbId,
    LeaseToken,
    Offset,
    SessionDep,
    SettingsDep,
    StoreDep,
    UploadSlot,
)
from service.auth import ReadAccess, SubmitAccess, WorkerAccess
from service.clock import aware
from service.edge import StrictRoute
from service.errors import Conflict, Invalid, NotFound
from service.models import DatasetRecord
from service.params import ListLimit
from service.schemas import MAP_NAME_PATTERN, DatasetFile, DatasetOut, DatasetSummary, Page

router = APIRouter(prefix="/datasets", tags=["datasets"], route_class=StrictRoute)
worker_router = APIRouter(prefix="/worker", tags=["worker"], route_class=StrictRoute)
DatasetRef = Annotated[str, PathParam(max_length=200, description="a dataset's name, or its id (digits)")]
FileName = Annotated[Literal["points", "transmitters"], PathParam(description="which file of the pair")]
Upload = Annotated[UploadFile | None, File()]
ColumnName = Annotated[str, StringConstraints(pattern=r"^(x|y|z|floor|group):[^:]{1,200}$")]
CSV = "text/csv; charset=utf-8"
_FILE = {200: {"description": "the file; X-Checksum-Sha256 is its digest", "content": {"text/csv": {}}}}


def dataset_summary(r: DatasetRecord) -> DatasetSummary:
    return DatasetSummary(id=r.id, name=r.name, format=r.format, transmitters=r.transmitters, points=r.points,
                          num_groups=len(r.groups), dropped_readings=r.dropped_readings,
                          heard_fraction=r.heard_fraction, has_floors=r.has_floors,
                          bounding_box=[r.x_min, r.y_min, r.x_max, r.y_max], created_at=aware(r.created_at))


def dataset_out(r: DatasetRecord) -> DatasetOut:
    files = [DatasetFile(name=name, sha256=getattr(r, f"{name}_sha256"), size=getattr(r, f"{name}_size"))
             for name in survey_files.FILES]
    return DatasetOut(**dataset_summary(r).model_dump(), groups=r.groups, files=files)


def _columns(given: list[str]) -> dict[str, str]:
    """``x:LONGITUDE`` pairs as read_survey's ``columns``."""
    out = {}
    for entry in given:
        field, _, column = entry.partition(":")
        if field in out:
            raise Invalid.at(["query", "column"], f"{field!r} is given twice")
        out[field] = column
    return out


def _expect(files: dict[str, UploadFile | None], wanted: tuple[str, ...], format: str) -> None:
    for field, upload in files.items():
        if field in wanted and upload is None:
            raise Invalid.at(["body", field], f"required for format {format!r}")
        if field not in wanted and upload is not None:
            raise Invalid.at(["body", field], f"not a file of format {format!r} (it takes {', '.join(wanted)})")


@router.post("", status_code=201, response_model=DatasetOut, summary="Upload a survey dataset",
             dependencies=[UploadSlot],
             responses={**links.DATASET, **links.SUBMIT,
                        **links.errors((409, "a dataset with this name exists"), 408,
                                       (413, "a file is larger than its cap, an archive unpacks to more, the "
                                             "files would cost more than a BEACON_LIMITS__* bound (ctx.limit "
                                             "names it), or the body is larger than BEACON_MAX_ARTIFACT_BYTES"),
                                       (422, "a parameter is invalid, or a file is not a survey: the reader's "
                                             "line naming the file, row and column, at the file's field")),
                        503: links.ERRORS[503]})
def upload_dataset(
    request: Request, db: DatabaseDep, store: StoreDep, settings: SettingsDep, _: SubmitAccess,
    name: Annotated[str, Query(min_length=1, max_length=200, pattern=MAP_NAME_PATTERN)],
    format: Annotated[Literal["csv", "tetam"], Query(description="csv: files points and transmitters; "
                                                                 "tetam: one archive")] = "csv",
    column: Annotated[list[ColumnName] | None,
                      Query(max_length=5, description="csv: a points column's own name, as x:LONGITUDE")] = None,
    ignore: Annotated[list[Annotated[str, StringConstraints(min_length=1, max_length=200)]] | None,
                      Query(max_length=1000, description="csv: points columns to skip")] = None,
    points: Upload = None, transmitters: Upload = None, archive: Upload = None,
):
    """A survey: ``format=csv`` takes the generic pair (multipart ``points``: ``x,y``,
    optional ``z``, ``floor``, ``group``, then a column per transmitter id in dBm, empty,
    ``100`` or ``NaN`` not heard; ``transmitters``: ``id,x,y`` and optional ``z,floor``),
    ``format=tetam`` a .zip or .tar.gz of the tetam layout (``cnf/tetam.dev``, ``hst/set_*``,
    ``trk/*.mbd``; 1 s windows). Read and checked whole before anything is stored; every bad
    row is a 422 naming the file, row and column. Stored as the generic CSV pair.

    The files are read with no transaction open (a sync route: in the thread pool, off the
    event loop), then the row is written in one short transaction: a slow upload holds no
    lock that heartbeats or reads wait on."""
    files = {"points": points, "transmitters": transmitters, "archive": archive}
    _expect(files, ("points", "transmitters") if format == "csv" else ("archive",), format)
    columns, ignore = _columns(column or []), ignore or []
    with db.session() as session:  # before any file is read; create_dataset checks again
        if queries.datasets.dataset_named(session, name=name) is not None:
            raise Conflict(f"a dataset named {name!r} exists")
    with survey_files.scratch_folder(request.app.state.scratch) as scratch:
        folder = Path(scratch)
        if format == "csv":
            survey = survey_files.read_csv_pair(points.file, transmitters.file, points_filename=points.filename,
                                                columns=columns, ignore=ignore, folder=folder,
                                                limits=settings.limits)
        else:
            survey = survey_files.read_tetam_archive(archive.file, folder=folder, limits=settings.limits)
        stored = survey_files.store_survey(survey, store, folder, "transmitters" if format == "csv" else "archive")
    with db.session() as session:  # committed before the response (a 2xx is durable)
        return dataset_out(queries.datasets.create_dataset(session, name=name, format=format, stored=stored))


@router.get("", response_model=Page[DatasetSummary], summary="List survey datasets",
            responses={**links.READ, **links.PARAMETERS})
def list_datasets(session: SessionDep, _: ReadAccess, limit: ListLimit = 100,
                  offset: Offset = 0):
    """Datasets by id, as summaries (no groups): ``limit`` up to 500 (default 100) from
    ``offset``; ``next_offset`` is null on the last page."""
    rows, total = queries.datasets.list_datasets(session, limit=limit, offset=offset)
    return Page[DatasetSummary].of([dataset_summary(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{ref}", response_model=DatasetOut, summary="Get a survey dataset",
            responses={**links.READ, **links.errors((404, "no dataset with this name or id")), **links.PARAMETERS})
def get_dataset(ref: DatasetRef, session: SessionDep, _: ReadAccess):
    """A dataset, by name or id: its summary, its groups and its two stored files."""
    return dataset_out(queries.datasets.resolve_dataset(session, ref=ref))


def _file_response(store, record: DatasetRecord, name: str) -> FileResponse:
    sha = getattr(record, f"{name}_sha256")
    return FileResponse(store.path(sha), media_type=CSV, filename=f"{record.name}-{name}.csv",
                        headers={"X-Checksum-Sha256": sha})


@router.get("/{ref}/files/{name}", summary="Download a survey dataset's file",
            responses={**_FILE, **links.READ, **links.errors((404, "no dataset with this name or id")),
                       **links.PARAMETERS})
def download_dataset_file(ref: DatasetRef, name: FileName, session: SessionDep, store: StoreDep, _: ReadAccess):
    """``points`` or ``transmitters``: the generic CSV the dataset was stored as."""
    return _file_response(store, queries.datasets.resolve_dataset(session, ref=ref), name)


@router.delete("/{ref}", status_code=204, summary="Delete a survey dataset",
               responses={**links.SUBMIT, **links.errors((404, "no dataset with this name or id"),
                                                         (409, "runs use the dataset")),
                          **links.PARAMETERS})
def delete_dataset(ref: DatasetRef, session: SessionDep, _: SubmitAccess):
    """Delete a dataset no run uses. A new dataset may take its name."""
    queries.datasets.delete_dataset(session, ref=ref)
    return Response(status_code=204)


@worker_router.get(protocol.DATASET_FILE_ROUTE, summary="Download a claimed job's dataset",
                   responses={**_FILE, **links.WORKER,
                              **links.errors((404, "the job's run uses no dataset of this id"), links.LEASE_LOST),
                              **links.PARAMETERS})
def worker_dataset_file(job_id: DbId, dataset_id: DbId, name: FileName, lease_token: LeaseToken,
                        session: SessionDep, store: StoreDep, _: WorkerAccess):
    """A file of the dataset the held job's spec names (``survey.dataset`` or
    ``propagation.fit.dataset``), for the
    worker holding the job's lease."""
    run = queries.runs.record(session, run_id=queue.held_job(session, job_id, lease_token).run_id)
    used = dataset_ref(run.spec)  # survey.dataset, or a localization's propagation.fit.dataset
    record = session.get(DatasetRecord, dataset_id) if type(used) is int and used == dataset_id else None
    if record is None:
        raise NotFound(f"job {job_id}'s run uses no dataset {dataset_id}")
    return _file_response(store, record, name)
