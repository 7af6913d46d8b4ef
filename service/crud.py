"""Small data-access functions with keyword-only arguments; routers stay thin."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer

from beaconlib import (
    BUILTIN_MAPS,
    BeaconLabError,
    ExperimentSpec,
    FloorPlan,
    JobState,
    check_runnable,
    config_key,
    from_dict,
    group_key,
    parse_spec,
    protocol,
)
from service import counters, metric_points, surveys, sweeps
from service.clock import now
from service.errors import Conflict, NotFound, SpecInvalid
from service.metric_points import finite
from service.models import MAX_ID, Artifact, Experiment, Job, MapRecord, Run


# -- maps -----------------------------------------------------------------------------------
def map_payload(record: MapRecord) -> dict:
    """The JSON map format, as a worker needs it."""
    sites = {"nx": record.site_grid[0], "ny": record.site_grid[1]} if record.site_grid else record.sites
    return {"name": record.name, "width": record.width, "height": record.height,
            "walls": record.walls, "sites": sites}


def plan_of(record: MapRecord) -> FloorPlan:
    return from_dict(map_payload(record))


def create_map(session: Session, *, plan: FloorPlan) -> MapRecord:
    if session.scalar(select(MapRecord.id).where(MapRecord.name == plan.name)) is not None:
        raise Conflict(f"a map named {plan.name!r} exists")
    record = MapRecord(
        name=plan.name, width=plan.width, height=plan.height, walls=plan.walls.tolist(),
        sites=plan.sites.tolist(), site_grid=list(plan.site_grid) if plan.site_grid else None,
        builtin=False, created_at=now(),
    )
    session.add(record)
    session.flush()
    return record


def resolve_map(session: Session, *, ref: str) -> MapRecord:
    """A map by name, or by id when ``ref`` is ASCII digits (map names are never all digits,
    so the two cannot be confused; "²".isdigit() is True, hence the ASCII test, and the
    length test keeps int() off a 5,000-digit string)."""
    if ref.isascii() and ref.isdigit():
        record = session.get(MapRecord, int(ref)) if len(ref) <= 10 and int(ref) <= MAX_ID else None
    else:
        record = session.scalars(select(MapRecord).where(MapRecord.name == ref)).first()
    if record is None:
        raise NotFound(f"map {ref!r} not found")
    return record


def delete_map(session: Session, *, ref: str) -> None:
    record = resolve_map(session, ref=ref)
    if record.builtin:
        raise Conflict("built-in maps cannot be deleted")
    if session.scalar(select(Run.id).where(Run.map_id == record.id).limit(1)) is not None:
        raise Conflict("the map is used by runs")
    session.delete(record)


# -- experiments ----------------------------------------------------------------------------
def _validate(spec_dict: dict, prefix: tuple) -> ExperimentSpec:
    try:
        return parse_spec(spec_dict)
    except ValidationError as exc:
        raise SpecInvalid.of(exc.errors(), prefix) from None


MAX_EXPERIMENT_SPEC_BYTES = 20 * 1024 * 1024  # the specs of all of an experiment's runs together


def _check_stored_size(stored: int, points: int) -> None:
    if stored > MAX_EXPERIMENT_SPEC_BYTES:
        raise SpecInvalid.at(["body", "sweep"], f"{points} point(s) would store {stored:,} bytes of specs or more; "
                             f"at most {MAX_EXPERIMENT_SPEC_BYTES:,}: sweep fewer points or smaller values")


def scoped_key(token_digest: str | None, idempotency_key: str | None) -> str | None:
    """Idempotency keys belong to the token that used them: another token sending the same
    key makes a new experiment, never sees the first token's. Stored as a digest of both."""
    if not idempotency_key:
        return None
    return hashlib.sha256(f"{token_digest or '-'}\n{idempotency_key}".encode()).hexdigest()


def submit_experiment(session: Session, *, body: dict, idempotency_key: str | None, max_attempts: int):
    """Create an experiment with one run (and job) per sweep point; returns (experiment, created).
    Every run's spec is checked to be runnable here (the checks a worker would make), so a
    spec that could only fail later is a 422 now. The steps: ``validate_submission`` (the
    body alone), ``resolve_points`` (each point against what is stored) and
    ``insert_experiment``; a replayed Idempotency-Key returns the experiment it made."""
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    if idempotency_key:
        existing = session.scalar(select(Experiment).where(Experiment.idempotency_key == idempotency_key))
        if existing is not None:
            if existing.body_sha256 != digest:
                raise Conflict("Idempotency-Key reused with a different body")
            return existing, False
    base, points = validate_submission(body)
    queued = resolve_points(session, points)
    experiment = insert_experiment(session, body=body, base=base, points=queued, idempotency_key=idempotency_key,
                                   body_sha256=digest, max_attempts=max_attempts)
    return experiment, True


def validate_submission(body: dict) -> tuple[ExperimentSpec, list[tuple[dict, dict]]]:
    """The body's own checks: its spec, the size its sweep would store, and the sweep's
    expansion; returns the base spec and (point, spec) per sweep point."""
    base = _validate(body["spec"], ("body", "spec"))
    # every point stores its own copy of the spec, sweep values included: a 450 kB spec (or
    # sweep value) swept 1,000 ways would be 450 MB from one small request. Estimated before
    # anything is copied, then counted on the normalised specs as they are made.
    sweep = body.get("sweep") or {}
    per_point = len(json.dumps(body["spec"])) + sum(max(len(json.dumps(v)) for v in values)
                                                     for values in sweep.values())
    _check_stored_size(per_point * sweeps.count(sweep), sweeps.count(sweep))
    try:
        points = sweeps.expand(body["spec"], body.get("sweep"))
    except sweeps.SweepError as exc:
        raise SpecInvalid.at(["body", *exc.loc], str(exc)) from None
    return base, points


@dataclass
class QueuedPoint:
    """A sweep point ready to be queued: its spec, the form its run stores, and its map."""

    point: dict
    spec: ExperimentSpec
    normalised: dict
    record: MapRecord


def resolve_points(session: Session, points: list[tuple[dict, dict]]) -> list[QueuedPoint]:
    """Each point against what is stored, in order (the first refusal is the 422): its spec
    validated, its dataset (a name kept as the stored id) and its map resolved, the stored
    size counted, and the spec checked to be runnable on that map."""
    queued, plans, stored = [], {}, 0
    for point, spec_dict in points:
        prefix = ("body", "sweep", *next(iter(point), "spec").split(".")) if point else ("body", "spec")
        spec = _validate(spec_dict, prefix)
        normalised = spec.model_dump(mode="json")  # what the run stores
        if spec.kind == "survey":  # a stored dataset's id or name, kept as its id
            normalised["survey"]["dataset"] = surveys.spec_dataset(session, survey=spec.survey, prefix=prefix,
                                                                   swept=bool(point))
        elif spec.kind == "localization" and spec.propagation.fit is not None:  # the same for a fitted model
            normalised["propagation"]["fit"]["dataset"] = surveys.fit_dataset(
                session, fit=spec.propagation.fit, prefix=prefix, swept=bool(point))
        if spec.kind == "localization" and spec.placement.locked_run is not None and spec.placement.locked is None:
            spec, normalised = _lock_run(session, spec, normalised, prefix)
        stored += len(json.dumps(normalised))
        _check_stored_size(stored, len(points))
        if spec.network.signal_csv is not None or spec.network.base_positions_csv is not None:
            raise SpecInvalid.at(["body", "spec", "network", "signal_csv"],
                                 "file paths are for local runs; the service cannot read them")
        try:
            if spec.kind == "survey" and not spec.needs_map:  # no floor plan: a frame over the survey's extent
                record = surveys.frame_map(session, dataset_id=normalised["survey"]["dataset"])
            else:
                record = resolve_map(session, ref=spec.map)
        except NotFound:
            raise SpecInvalid.at([*prefix[:2], "map"] if not point else list(prefix),
                                 f"unknown map {spec.map!r}: use a built-in ({', '.join(BUILTIN_MAPS)}) "
                                 "or a stored map's name or id") from None
        try:
            if record.id not in plans:
                plans[record.id] = plan_of(record)
            check_runnable(spec, plans[record.id])
        except BeaconLabError as exc:
            loc = [*prefix[:2], *exc.loc] if not point else list(prefix)
            raise SpecInvalid.at(loc, exc.message) from None
        queued.append(QueuedPoint(point, spec, normalised, record))
    return queued


def _lock_run(session: Session, spec: ExperimentSpec, normalised: dict, prefix: tuple) -> tuple[ExperimentSpec, dict]:
    """``placement.locked_run``: that run's beacons written into ``placement.locked`` (the
    stored spec then says what was locked, whatever happens to the run later)."""
    loc = [*prefix[:2], "placement", "locked_run"]
    run = session.get(Run, spec.placement.locked_run)
    if run is None or not (run.placement or {}).get("beacons"):
        raise SpecInvalid.at(loc, f"no run {spec.placement.locked_run} with a placement to lock")
    if run.placement.get("channels") != spec.channels:
        raise SpecInvalid.at(loc, f"run {run.id} placed beacons on {run.placement.get('channels')} channels; "
                             f"this spec has {spec.channels}")
    normalised = {**normalised, "placement": {**normalised["placement"], "locked": [
        {"x": b["x"], "y": b["y"], "channel": b["channel"]} for b in run.placement["beacons"]]}}
    return _validate(normalised, prefix), normalised


def insert_experiment(session: Session, *, body: dict, base: ExperimentSpec, points: list[QueuedPoint],
                      idempotency_key: str | None, body_sha256: str, max_attempts: int) -> Experiment:
    """The experiment, and a run and a queued job per point (a job's group key: the jobs of
    this sweep a worker may train as one model). A concurrent submission with the same
    Idempotency-Key is a 409."""
    t = now()
    experiment = Experiment(
        name=base.name, submitted=body, spec=base.model_dump(mode="json"), sweep=body.get("sweep"),
        priority=body.get("priority", 0), idempotency_key=idempotency_key, body_sha256=body_sha256, created_at=t,
    )
    session.add(experiment)
    try:
        session.flush()
    except IntegrityError:  # a concurrent submission with the same key won the race
        raise Conflict("a submission with this Idempotency-Key is in progress; retry") from None
    for queued in points:
        spec = queued.spec
        run = Run(
            experiment_id=experiment.id, map_id=queued.record.id, sweep_point=queued.point,
            spec=queued.normalised, kind=spec.kind, method=spec.method_label,
            propagation=spec.propagation.preset, channels=spec.channels, seed=spec.seed,
            training_preset=spec.training.preset, protocol=spec.evaluation_protocol,
            config_key=config_key(queued.normalised), created_at=t,
        )
        session.add(run)
        session.flush()
        requires = "cuda" if spec.training.device == "cuda" else None
        key = group_key(spec)  # the jobs of this sweep that a worker may train as one model
        session.add(Job(run_id=run.id, state=JobState.QUEUED, priority=experiment.priority, attempts=0,
                        max_attempts=max_attempts, requires=requires, progress=0.0, created_at=t,
                        group_key=f"{experiment.id}:{key}" if key else None))
    session.flush()
    return experiment


# -- runs -----------------------------------------------------------------------------------
ORDERABLE = {"metrics.rmse": Run.rmse, "metrics.max_error": Run.max_error,
             "metrics.num_beacons": Run.num_beacons, "created_at": Run.created_at, "id": Run.id}


def list_runs(session: Session, *, filters: dict[str, Any], order_by: str, limit: int, offset: int):
    # the map's name as a correlated subquery, evaluated for the page's rows only: a join
    # would let the planner loop over maps first and lose the metric index's order
    map_name = select(MapRecord.name).where(MapRecord.id == Run.map_id).scalar_subquery()
    query = select(Run, Job, map_name).join(Job, Job.run_id == Run.id)
    conditions = []
    if filters.get("experiment_id") is not None:
        conditions.append(Run.experiment_id == filters["experiment_id"])
    if filters.get("map"):
        record = resolve_map(session, ref=filters["map"])
        conditions.append(Run.map_id == record.id)
    for key, column in (("kind", Run.kind), ("method", Run.method), ("state", Job.state),
                        ("channels", Run.channels), ("propagation", Run.propagation)):
        if filters.get(key) is not None:
            conditions.append(column == filters[key])
    query = query.where(*conditions)
    name = order_by.lstrip("-")
    descending = order_by.startswith("-")
    column = ORDERABLE[name]
    # ties go by id in the sort's direction, so an (x, id) index serves the whole order
    order = [column.desc(), Run.id.desc()] if descending else [column.asc(), Run.id.asc()]
    counted = select(func.count()).select_from(Run).join(Job, Job.run_id == Run.id)
    total = session.scalar(counted.where(*conditions))
    # a listing shows summaries: the JSON columns (spec, metrics, placement, error map) stay unread
    query = query.options(defer(Run.spec), defer(Run.metrics), defer(Run.placement), defer(Run.error_map))
    if not name.startswith("metrics."):
        return session.execute(query.order_by(*order).limit(limit).offset(offset)).all(), total
    # Runs without the metric come last on both databases. Two queries instead of one
    # "ORDER BY x IS NULL, x": that expression has no index, so every matching run would be
    # sorted for each page; this way the first page reads the index in order.
    measured = session.execute(query.where(column.is_not(None)).order_by(*order).limit(limit).offset(offset)).all()
    if len(measured) == limit:
        return measured, total
    if measured or offset == 0:
        skip = 0
    else:  # the page starts past the measured runs
        skip = offset - session.scalar(counted.where(*conditions, column.is_not(None)))
    unmeasured = session.execute(query.where(column.is_(None)).order_by(order[1])
                                 .limit(limit - len(measured)).offset(max(skip, 0))).all()
    return measured + unmeasured, total


def get_run(session: Session, *, run_id: int) -> tuple[Run, Job, str]:
    row = session.execute(
        select(Run, Job, MapRecord.name).join(Job, Job.run_id == Run.id)
        .join(MapRecord, MapRecord.id == Run.map_id).where(Run.id == run_id)
    ).first()
    if row is None:
        raise NotFound(f"run {run_id} not found")
    return row


def store_result(session: Session, *, run: Run, result: dict) -> None:
    """Store a result document already validated against the result schema
    (``beaconlib.results.validate_result``): finite metrics, increasing iterations."""
    metrics = result.get("metrics") or {}
    run.metrics = metrics
    run.rmse = finite(metrics.get("rmse"))
    run.max_error = finite(metrics.get("max_error"))
    nb = metrics.get("num_beacons")
    run.num_beacons = nb if isinstance(nb, int) and not isinstance(nb, bool) else None
    run.placement = result.get("placement")
    run.error_map = result.get("error_map")
    # the stored history becomes the result's own: points an earlier lease (or this one's
    # heartbeats) sent are live progress, not the run's record
    metric_points.clear(session, run_id=run.id)
    history = result.get("history") or {}
    iterations = history.get("iteration")
    if iterations:
        points = [
            {"name": name, "iteration": it, "value": v}
            for name, values in history.items() if name != "iteration"
            for it, v in zip(iterations, values, strict=True)
        ]  # metric_points.add leaves out the nulls
        metric_points.add(session, run_id=run.id, points=points)


def referenced_digests(session: Session) -> set[str]:
    return set(session.scalars(select(Artifact.sha256).distinct())) | surveys.dataset_digests(session)


def artifacts_of(session: Session, *, run_id: int) -> list[Artifact]:
    return list(session.scalars(select(Artifact).where(Artifact.run_id == run_id).order_by(Artifact.name)))


def put_artifact(session: Session, *, run_id: int, name: str, sha256: str, size: int, content_type: str,
                 job: Job) -> Artifact:
    """Store or replace a run's file, noting the attempt and the lease it came under."""
    existing = session.scalar(select(Artifact).where(Artifact.run_id == run_id, Artifact.name == name))
    if existing is None:
        existing = Artifact(run_id=run_id, name=name, created_at=now())
        session.add(existing)
    existing.sha256, existing.size, existing.content_type, existing.created_at = sha256, size, content_type, now()
    existing.attempt, existing.lease_sha256 = job.attempts, job.lease_token_sha256
    session.flush()
    return existing


def keep_artifacts_of_lease(session: Session, *, run_id: int, lease_sha256: str) -> None:
    """A finished run shows the files of the lease that finished it: an earlier holder's
    uploads (a released or expired attempt) go, and their bytes are collected later."""
    session.execute(delete(Artifact).where(Artifact.run_id == run_id, Artifact.name != protocol.TRACEBACK_FILE,
                                           (Artifact.lease_sha256 != lease_sha256) | Artifact.lease_sha256.is_(None)))


def drop_artifact(session: Session, *, run_id: int, name: str) -> None:
    session.execute(delete(Artifact).where(Artifact.run_id == run_id, Artifact.name == name))


def delete_run(session: Session, *, run_id: int) -> Run:
    """Delete a run with its job, metric points and artifact rows (the database cascades;
    the files' bytes go with the next collection). A worker holding its job loses the lease
    (its next call is a 409). Its experiment stays, with the runs it has left."""
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"run {run_id} not found")
    session.execute(delete(Run).where(Run.id == run_id))
    session.expunge(run)
    counters.bump(session)  # gone from every cached result at once
    return run
