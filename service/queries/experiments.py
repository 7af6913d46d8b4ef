"""Experiments: the experiments page's rows (filtered, each with its runs counted per state,
its best RMSE beside chance and what sets its configuration apart), the API's listing, an
experiment with its runs, and what its recording is built from. Each reads the page's rows
only (the counts of a page are grouped over its own experiments' runs, through the
``ix_runs_experiment`` index), so a page costs the same with 100 runs or 100,000; a filter
reads index entries, never a run's row (``benchmarks/page_latency.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session, defer

from beaconlib import JobState, distinguishing_settings
from service.errors import NotFound
from service.models import Experiment, Job, MapRecord, MetricPoint, Run

FINAL = [s.value for s in JobState if s.final]  # succeeded, failed, cancelled: the bar's order


def get(session: Session, *, experiment_id: int) -> Experiment:
    return NotFound.unless(session.get(Experiment, experiment_id), f"experiment {experiment_id}")


def newest(session: Session, *, limit: int, offset: int) -> tuple[list[tuple[Experiment, int]], int]:
    """Experiments newest first with how many runs each has (one grouped count for the
    page), and how many experiments there are."""
    total = session.scalar(select(func.count()).select_from(Experiment))
    rows = session.scalars(select(Experiment).order_by(Experiment.id.desc()).limit(limit).offset(offset)).all()
    counts = dict(session.execute(select(Run.experiment_id, func.count()).where(
        Run.experiment_id.in_([e.id for e in rows])).group_by(Run.experiment_id)).all()) if rows else {}
    return [(e, counts.get(e.id, 0)) for e in rows], total


def with_maps(session: Session, *, experiment_id: int):
    """(run, job, map name) of every run of the experiment, by id."""
    return session.execute(
        select(Run, Job, MapRecord.name).join(Job, Job.run_id == Run.id)
        .join(MapRecord, MapRecord.id == Run.map_id).where(Run.experiment_id == experiment_id).order_by(Run.id)
    ).all()


def recording_runs(session: Session, *, experiment_id: int, limit: int) -> list[Run]:
    """The first ``limit`` runs of the experiment, whole (an experiment's recording draws them)."""
    return list(session.scalars(select(Run).where(Run.experiment_id == experiment_id).order_by(Run.id).limit(limit)))


@dataclass
class ExperimentRow:
    id: int
    name: str
    created_at: object
    kinds: list[str] = field(default_factory=list)
    maps: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    running: list[tuple[int, float]] = field(default_factory=list)  # (run id, progress 0..1)
    preset: str | None = None
    settings: dict = field(default_factory=dict)  # what its base spec sets apart from its preset
    swept: list[str] = field(default_factory=list)  # the sweep's keys
    best_rmse: float | None = None
    chance_rmse: float | None = None  # the best run's chance reference (always answering the centre)

    @property
    def segments(self) -> list[tuple[str, float]]:
        """The progress bar by outcome: (state, fraction of all runs), finished ones first,
        then the running ones' progress; a cancelled run is never shown as done."""
        if not self.total:
            return []
        out = [(s, self.counts.get(s, 0) / self.total) for s in FINAL]
        out.append(("running", sum(p for _, p in self.running) / self.total))
        return [(s, f) for s, f in out if f > 0]

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def done_fraction(self) -> float:
        """Finished runs plus the running ones' progress, over all runs."""
        finished = sum(self.counts.get(s, 0) for s in FINAL)
        return (finished + sum(p for _, p in self.running)) / self.total if self.total else 0.0


def _like(text: str) -> str:
    return "%" + text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"


def page(session: Session, *, state: str | None, map_id: int | None, kind: str | None, text: str | None,
                limit: int, offset: int) -> tuple[list[ExperimentRow], int]:
    """One page of experiments, newest first, filtered; and how many match."""
    conditions = []
    if text:
        conditions.append(Experiment.name.ilike(_like(text), escape="\\"))
    # an experiment matches when one of its runs matches every run filter. Two ways to find
    # them, both in indexes alone (migration 0007), and the one that reads less is taken: when
    # fewer runs match than there are experiments (a state few jobs are in, a rarely used map),
    # those runs are listed once (the jobs' (state, run id) index, the runs' (map, kind,
    # experiment) or (kind, experiment)); otherwise each experiment is asked whether it has
    # one (the runs' (experiment, map, kind) index), which its first runs mostly answer
    run_filters = [Run.map_id == map_id] if map_id is not None else []
    run_filters += [Run.kind == kind] if kind else []
    if state or run_filters:
        experiments_held = session.scalar(select(func.count()).select_from(Experiment))
        candidates = (select(Job.run_id).where(Job.state == state) if state
                      else select(Run.experiment_id).where(*run_filters))
        few = session.scalar(select(func.count()).select_from(
            candidates.limit(experiments_held + 1).subquery())) <= experiments_held
        if few:
            listed = select(Run.experiment_id).where(*run_filters)
            conditions.append(Experiment.id.in_(listed.where(Run.id.in_(candidates)) if state else listed))
        else:
            has = select(Run.id).where(Run.experiment_id == Experiment.id, *run_filters)
            if state:
                has = has.join(Job, Job.run_id == Run.id).where(Job.state == state)
            conditions.append(has.exists())
    # the page and the count of all matches in one statement (the filters' runs found once)
    found = session.execute(select(Experiment.id, Experiment.name, Experiment.created_at, func.count().over(),
                                   Experiment.spec, Experiment.sweep)
                            .where(*conditions).order_by(Experiment.id.desc()).limit(limit).offset(offset)).all()
    if found:
        total = found[0][3]
    else:  # none, or a page past the last
        total = session.scalar(select(func.count()).select_from(Experiment).where(*conditions)) if offset else 0
    rows = {i: _experiment_row(i, name, created, spec, sweep) for i, name, created, _, spec, sweep in found}
    if rows:
        ids = list(rows)
        # each experiment's best RMSE, off the (experiment, rmse) index (migration 0009)
        for eid, best in session.execute(select(Run.experiment_id, func.min(Run.rmse))
                                         .where(Run.experiment_id.in_(ids)).group_by(Run.experiment_id)):
            rows[eid].best_rmse = best
        for row in rows.values():  # its best run's chance: one row each, found through the same index
            if row.best_rmse is None:
                continue
            metrics = session.scalar(select(Run.metrics).where(Run.experiment_id == row.id, Run.rmse == row.best_rmse)
                                     .order_by(Run.id).limit(1))
            chance = (metrics or {}).get("chance_rmse")
            row.chance_rmse = chance if isinstance(chance, int | float) else None
        for eid, st, n in session.execute(
                select(Run.experiment_id, Job.state, func.count()).join(Job, Job.run_id == Run.id)
                .where(Run.experiment_id.in_(ids)).group_by(Run.experiment_id, Job.state)):
            rows[eid].counts[str(st)] = n
        for eid, k, name in session.execute(
                select(Run.experiment_id, Run.kind, MapRecord.name).join(MapRecord, MapRecord.id == Run.map_id)
                .where(Run.experiment_id.in_(ids)).group_by(Run.experiment_id, Run.kind, MapRecord.name)):
            if k not in rows[eid].kinds:
                rows[eid].kinds.append(k)
            if name not in rows[eid].maps:
                rows[eid].maps.append(name)
        for rid, eid, progress in session.execute(
                select(Run.id, Run.experiment_id, Job.progress).join(Job, Job.run_id == Run.id)
                .where(Run.experiment_id.in_(ids), Job.state == JobState.RUNNING).order_by(Run.id)):
            rows[eid].running.append((rid, float(progress or 0.0)))
    return list(rows.values()), total or 0


SHOWN_ELSEWHERE = {"map", "kind", "name", "seed"}


def _experiment_row(ident: int, name: str, created, spec: dict | None, sweep: dict | None) -> ExperimentRow:
    """An experiments-page row with what sets its configuration apart (its preset, the
    settings its base spec changes from the preset's, the keys it sweeps)."""
    row = ExperimentRow(ident, name, created)
    spec = spec or {}
    row.preset = (spec.get("training") or {}).get("preset") or spec.get("preset")
    try:
        row.settings = {k: v for k, v in distinguishing_settings(spec).items() if k not in SHOWN_ELSEWHERE}
    except Exception:  # noqa: BLE001 (a stored spec this version no longer parses)
        row.settings = {}
    row.swept = sorted((sweep or {}).keys())
    return row


def runs_of(session: Session, *, experiment_id: int):
    """(run, job) of every run of the experiment, by id (the heavy JSON columns unread)."""
    return session.execute(
        select(Run, Job).join(Job, Job.run_id == Run.id).where(Run.experiment_id == experiment_id)
        .options(defer(Run.spec), defer(Run.placement), defer(Run.error_map)).order_by(Run.id)).all()


def recording_fingerprint(session: Session, *, experiment_id: int, max_runs: int) -> str:
    """What an experiment's recording is built from, in a string that changes whenever the
    recording would: each of its first ``max_runs`` runs with its job's state, progress,
    attempts and finish, and the count and newest id of their metric points."""
    rows = session.execute(select(Run.id, Job.state, Job.progress, Job.attempts, Job.finished_at)
                           .join(Job, Job.run_id == Run.id).where(Run.experiment_id == experiment_id)
                           .order_by(Run.id).limit(max_runs)).all()
    ids = [r[0] for r in rows]
    points = (tuple(session.execute(select(func.count(), func.max(MetricPoint.id))
                                    .where(MetricPoint.run_id.in_(ids))).one()) if ids else ())
    return repr((experiment_id, [tuple(str(v) for v in r) for r in rows], points))
