"""Submitting an experiment: the body checked alone, each sweep point against what is stored
(its dataset, its map, a locked run's beacons), every run checked runnable there, then the
experiment, its runs and their queued jobs in one transaction. A spec that could only fail
later is a 422 now."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from beaconlib import (
    BUILTIN_MAPS,
    BeaconLabError,
    ExperimentSpec,
    JobState,
    check_runnable,
    config_key,
    group_key,
    parse_spec,
)
from service import sweeps
from service.clock import now
from service.errors import Conflict, NotFound, SpecInvalid, entry
from service.models import Experiment, Job, MapRecord, Run
from service.queries import datasets, maps


def _validate(spec_dict: dict, prefix: tuple, point: dict | None = None) -> ExperimentSpec:
    try:
        return parse_spec(spec_dict)
    except ValidationError as exc:
        if point:  # each refusal at the swept key it comes of
            raise SpecInvalid([entry(sweeps.sweep_loc(point, e["loc"]), e["msg"], e["type"])
                               for e in exc.errors()]) from None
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
        spec = _validate(spec_dict, prefix, point)
        normalised = spec.model_dump(mode="json")  # what the run stores
        if spec.kind == "survey":  # a stored dataset's id or name, kept as its id
            normalised["survey"]["dataset"] = datasets.spec_dataset(session, survey=spec.survey, prefix=prefix,
                                                                   point=point)
        elif spec.kind == "localization" and spec.propagation.fit is not None:  # the same for a fitted model
            normalised["propagation"]["fit"]["dataset"] = datasets.fit_dataset(
                session, fit=spec.propagation.fit, prefix=prefix, point=point)
        if spec.kind == "localization" and spec.placement.locked_run is not None and spec.placement.locked is None:
            spec, normalised = _lock_run(session, spec, normalised, prefix, point)
        stored += len(json.dumps(normalised))
        _check_stored_size(stored, len(points))
        if spec.network.signal_csv is not None or spec.network.base_positions_csv is not None:
            raise SpecInvalid.at(["body", "spec", "network", "signal_csv"],
                                 "file paths are for local runs; the service cannot read them")
        try:
            if spec.kind == "survey" and not spec.needs_map:  # no floor plan: a frame over the survey's extent
                record = datasets.frame_map(session, dataset_id=normalised["survey"]["dataset"])
            else:
                record = maps.resolve(session, ref=spec.map)
        except NotFound:
            raise SpecInvalid.at([*prefix[:2], "map"] if not point else sweeps.sweep_loc(point, ("map",)),
                                 f"unknown map {spec.map!r}: use a built-in ({', '.join(BUILTIN_MAPS)}) "
                                 "or a stored map's name or id") from None
        try:
            if record.id not in plans:
                plans[record.id] = maps.plan_of(record)
            check_runnable(spec, plans[record.id])
        except BeaconLabError as exc:
            loc = [*prefix[:2], *exc.loc] if not point else sweeps.sweep_loc(point, exc.loc)
            raise SpecInvalid.at(loc, exc.message) from None
        queued.append(QueuedPoint(point, spec, normalised, record))
    return queued


def _lock_run(session: Session, spec: ExperimentSpec, normalised: dict, prefix: tuple,
              point: dict | None = None) -> tuple[ExperimentSpec, dict]:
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
    return _validate(normalised, prefix, point), normalised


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
