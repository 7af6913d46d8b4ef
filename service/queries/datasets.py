"""Survey datasets in the database: create, find by name or id, list, delete (unused ones
only), and the reference a ``survey`` spec (or a fitted propagation) makes.

A run uses a dataset when its stored spec's ``survey.dataset`` is the dataset's id (submit
resolves a name to the id, ``spec_dataset``). The reference is checked under a row lock on
PostgreSQL (a shared one at submit, an exclusive one at delete), so a submit and a delete
of the same dataset cannot both succeed; SQLite's writers take turns anyway."""

from __future__ import annotations

from sqlalchemy import and_, func, or_, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from beaconlib import BeaconLabError, JobState, keep_range
from service.clock import now
from service.errors import Conflict, NotFound, SpecInvalid
from service.models import MAX_ID, DatasetRecord, Job, MapRecord, Run
from service.survey_files import StoredSurvey
from service.sweeps import sweep_loc


def create_dataset(session: Session, *, name: str, format: str, stored: StoredSurvey) -> DatasetRecord:
    if dataset_named(session, name=name) is not None:
        raise Conflict(f"a dataset named {name!r} exists")
    summary = stored.survey.summary()
    x_min, y_min, x_max, y_max = summary["extent"]
    record = DatasetRecord(
        name=name, format=format, transmitters=summary["transmitters"], points=summary["points"],
        groups=summary["groups"], dropped_readings=summary["dropped_readings"],
        heard_fraction=summary["heard_fraction"], has_floors=stored.survey.floor is not None,
        x_min=x_min, y_min=y_min, x_max=x_max, y_max=y_max,
        points_sha256=stored.files["points"][0], points_size=stored.files["points"][1],
        transmitters_sha256=stored.files["transmitters"][0], transmitters_size=stored.files["transmitters"][1],
        created_at=now(),
    )
    session.add(record)
    session.flush()
    return record


def dataset_named(session: Session, *, name: str) -> int | None:
    return session.scalar(select(DatasetRecord.id).where(DatasetRecord.name == name))


def resolve_dataset(session: Session, *, ref: str, lock: str | None = None) -> DatasetRecord:
    """A dataset by name, or by id when ``ref`` is ASCII digits (names are never all
    digits, as map names). ``lock``: ``"share"`` or ``"update"`` locks the row (PostgreSQL)."""
    query = select(DatasetRecord)
    if ref.isascii() and ref.isdigit():
        query = query.where(DatasetRecord.id == int(ref)) if len(ref) <= 10 and int(ref) <= MAX_ID else None
    else:
        query = query.where(DatasetRecord.name == ref)
    if query is not None and lock is not None:
        query = query.with_for_update(read=lock == "share")
    record = session.scalars(query).first() if query is not None else None
    if record is None:
        raise NotFound(f"dataset {ref!r} not found")
    return record


def list_datasets(session: Session, *, limit: int, offset: int) -> tuple[list[DatasetRecord], int]:
    total = session.scalar(select(func.count()).select_from(DatasetRecord))
    rows = session.scalars(select(DatasetRecord).order_by(DatasetRecord.id).limit(limit).offset(offset)).all()
    return list(rows), total


def runs_using(session: Session, dataset_id: int):
    """The runs whose stored spec names ``dataset_id`` (a survey's ``survey.dataset``, a
    localization's ``propagation.fit.dataset``; a statement of their ids). Compared
    as text on PostgreSQL, where a cast of a value that is no number would be an error;
    SQLite's ``json_extract`` gives the number itself."""
    named = Run.spec["survey"]["dataset"], Run.spec["propagation"]["fit"]["dataset"]
    if session.get_bind().dialect.name == "postgresql":
        match = [value.as_string() == str(dataset_id) for value in named]
    else:
        match = [value.as_integer() == dataset_id for value in named]
    return select(Run.id).where(or_(and_(Run.kind == "survey", match[0]), and_(Run.kind == "localization", match[1])))


def scored_by(session: Session, *, dataset_ids: list[int]) -> dict[int, int]:
    """The latest succeeded survey run of each of ``dataset_ids`` that has one (dataset id ->
    run id), in one statement (compared as ``runs_using`` compares)."""
    if not dataset_ids:
        return {}
    named = Run.spec["survey"]["dataset"]
    if session.get_bind().dialect.name == "postgresql":
        value, wanted = named.as_string(), [str(i) for i in dataset_ids]
    else:
        value, wanted = named.as_integer(), list(dataset_ids)
    rows = session.execute(select(value, func.max(Run.id)).join(Job, Job.run_id == Run.id)
                           .where(Run.kind == "survey", Job.state == JobState.SUCCEEDED, value.in_(wanted))
                           .group_by(value))
    return {int(dataset): run for dataset, run in rows}


def frame_size(data: DatasetRecord) -> tuple[float, float]:
    """The width and height of a survey's frame: from (0, 0) to ``FRAME_MARGIN`` beyond its points."""
    return max(data.x_max, 0.0) + FRAME_MARGIN, max(data.y_max, 0.0) + FRAME_MARGIN


def delete_dataset(session: Session, *, ref: str) -> None:
    record = resolve_dataset(session, ref=ref, lock="update")
    if session.scalar(runs_using(session, record.id).limit(1)) is not None:
        raise Conflict(f"dataset {record.name!r} is used by runs")
    session.delete(record)
    session.flush()


def spec_dataset(session: Session, *, survey, prefix: tuple, point: dict | None = None) -> int:
    """The id of the stored dataset a submitted ``survey`` section names (``dataset``: an id,
    or a dataset's name), locked against a concurrent delete until the submit commits. A 422
    (at ``prefix`` + ``survey.<field>``, or at the swept key when ``point`` is a sweep point's) for a dataset
    that is not stored (a path is for local runs: the service reads no files of the
    submitter's), a ``window`` (a stored dataset is used as it was stored), split groups the
    dataset does not have, or a ``keep`` range beyond its transmitters (which a local run
    finds only when it has read the files)."""

    def refuse(field: tuple, msg: str):
        loc = sweep_loc(point, ("survey", *field)) if point else [*prefix[:2], "survey", *field]
        return SpecInvalid.at(loc, msg)

    ref = survey.dataset
    try:
        record = resolve_dataset(session, ref=str(ref), lock="share")
    except NotFound:
        raise refuse(("dataset",), f"unknown dataset {ref!r}: the service takes a stored dataset's id or name "
                                "(upload it with POST /api/v1/datasets); file paths are for local runs") from None
    if survey.window is not None:
        raise refuse(("window",), "a stored dataset is used as it was stored (a tetam upload is cut into 1 s "
                               "windows); window is for local tetam folders")
    split = survey.split
    for side in ("train", "test") if split.by == "group" else ():
        unknown = sorted(set(getattr(split, side)) - set(record.groups))
        if unknown:
            raise refuse(("split", side), f"group(s) {unknown[:20]} are not in dataset {record.name!r}, whose "
                                          f"groups are {record.groups[:50]}")
    if split.by == "random" and (record.points < 3 or len(record.groups) == 1 and record.x_min == record.x_max
                                 and record.y_min == record.y_max):
        raise refuse(("split",), f"dataset {record.name!r} has {record.points} sample(s) at one (group, position) or "
                              "fewer than 3: a random split needs a test and a training part")
    if survey.keep is not None:
        try:
            keep_range(survey.keep.k_min, survey.keep.k_max, record.transmitters)
        except BeaconLabError as error:
            loc = error.loc[1:] if len(error.loc) > 1 and error.loc[0] == "survey" else error.loc
            raise refuse(loc, f"{error.message} (dataset {record.name!r})") from None
    return record.id


FRAME_MARGIN = 1.0  # metres beyond the survey's points in the frame of a survey run without a floor plan


def frame_map(session: Session, *, dataset_id: int) -> MapRecord:
    """The map record of a survey run without a floor plan (every run has one): no walls,
    from (0, 0) to 1 m beyond the dataset's points, stored once per dataset under a name no
    upload can take (``survey-frame:<id>``). Only drawings use it (a point at negative
    coordinates falls outside them): ``run_survey`` runs such a spec without a plan, as
    locally, so the numbers are the local run's."""
    name = f"survey-frame:{dataset_id}"
    record = session.scalars(select(MapRecord).where(MapRecord.name == name)).first()
    if record is not None:
        return record
    width, height = frame_size(session.get(DatasetRecord, dataset_id))
    record = MapRecord(name=name, width=width, height=height, walls=[], sites=[[width / 2, height / 2]],
                       site_grid=None, builtin=False, created_at=now())
    try:
        with session.begin_nested():  # a concurrent submit may store it first
            session.add(record)
    except IntegrityError:
        return session.scalars(select(MapRecord).where(MapRecord.name == name)).one()
    return record


def fit_dataset(session: Session, *, fit, prefix: tuple, point: dict | None = None) -> int:
    """The id of the stored dataset a localization spec's ``propagation.fit`` names, locked
    as ``spec_dataset`` locks it; a 422 at ``propagation.fit.<field>`` (or the sweep value)
    for one not stored, a ``window``, or fitted groups the dataset does not have."""

    def refuse(field: str, msg: str):
        loc = sweep_loc(point, ("propagation", "fit", field)) if point else [*prefix[:2], "propagation", "fit", field]
        return SpecInvalid.at(loc, msg)

    try:
        record = resolve_dataset(session, ref=str(fit.dataset), lock="share")
    except NotFound:
        raise refuse("dataset", f"unknown dataset {fit.dataset!r}: the service takes a stored dataset's id or "
                                "name (upload it with POST /api/v1/datasets); file paths are for local runs") from None
    if fit.window is not None:
        raise refuse("window", "a stored dataset is used as it was stored; window is for local tetam folders")
    unknown = sorted(set(fit.groups or ()) - set(record.groups))
    if unknown:
        raise refuse("groups", f"group(s) {unknown[:20]} are not in dataset {record.name!r}, whose groups are "
                               f"{record.groups[:50]}")
    return record.id


def dataset_digests(session: Session) -> set[str]:
    """Every file digest a dataset keeps (the artifact collector must not take them)."""
    rows = session.execute(select(DatasetRecord.points_sha256, DatasetRecord.transmitters_sha256)).all()
    return {digest for row in rows for digest in row}
