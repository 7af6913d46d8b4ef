"""The leaderboard, whole: the grouping query (one row per configuration), its rows as the
API and the page show them, and the cache both read (``app.state.leaderboard``), versioned by
the ``results`` counter so a completion or a deletion is seen at once."""

from __future__ import annotations

import threading
from decimal import Decimal, localcontext

from sqlalchemy import Numeric, case, cast, func, select
from sqlalchemy.orm import Session, aliased

from beaconlib import JobState, distinguishing_settings
from service import counters
from service.models import Job, MapRecord, Run
from service.queries import maps
from service.schemas import LeaderboardRow

# a row: one configuration (config_key: the whole spec but the seed), shown by these columns
LEADERBOARD_GROUP = ("map_id", "propagation", "channels", "training_preset", "protocol", "method", "config_key")
# a group whose RMSEs all lie in here (or are 0) is summed as plain floats: no sum or square
# of one can overflow or underflow; any other group's sums are taken again, exactly
PLAIN_SUMS = (1e-150, 1e140)


def leaderboard(session: Session, *, map_ref: str | None, propagation: str | None, channels: int | None):
    """Per (map, propagation, channels, training preset, evaluation protocol, method): the
    succeeded ``localization`` runs' count, seeds, a ``scale`` and the sum and sum of squares
    of each RMSE divided by it (the mean and standard deviation are the caller's arithmetic,
    ``service.api.misc.leaderboard_row``) and the best single run (lowest RMSE, the lowest
    id on a tie), in the table's order (map name, set-up, mean RMSE).

    Grouped in SQL, per seed first (in the order of the ``ix_runs_leaderboard`` index, which
    holds every column read: no run's row, with its JSON columns, is read), then per group;
    each group's best run is a walk of ``ix_runs_leaderboard_best`` in (rmse, id) order.
    No valid RMSE can overflow or underflow the sums, which would break the leaderboard for
    every reader (1e155 overflowed ``sum(rmse * rmse)``: PostgreSQL raised, SQLite gave
    null): a group with an RMSE outside ``PLAIN_SUMS`` is summed again, on PostgreSQL as
    ``numeric`` (exact, no float8 range; scale 1), on SQLite of rmse / its largest RMSE (the
    scale; each sum at most the count)."""
    conditions = [Job.state == JobState.SUCCEEDED, Run.rmse.is_not(None), Run.kind == "localization"]
    if map_ref:
        conditions.append(Run.map_id == maps.resolve(session, ref=map_ref).id)
    if propagation:
        conditions.append(Run.propagation == propagation)
    if channels:
        conditions.append(Run.channels == channels)
    keys = [getattr(Run, k) for k in LEADERBOARD_GROUP]
    low, high = PLAIN_SUMS
    plain = Run.rmse <= high
    exact = session.get_bind().dialect.name == "postgresql"
    # PostgreSQL sums numeric, exactly: float8 sums cancel in squares - total^2 / n (equal RMSEs
    # gave a std of 7e-9, not 0); SQLite has no exact type and sums floats
    value = cast(Run.rmse, Numeric) if exact else Run.rmse
    per_seed = (
        select(*keys, Run.seed, func.count().label("runs"), func.sum(case((plain, value))).label("total"),
               func.sum(case((plain & ((Run.rmse >= low) | (Run.rmse == 0)), value * value))).label("squares"),
               func.min(Run.rmse).label("least"), func.max(Run.rmse).label("most"),
               func.sum(Run.num_beacons).label("beacons"), func.count(Run.num_beacons).label("counted"))
        .join(Job, Job.run_id == Run.id).where(*conditions).group_by(*keys, Run.seed).subquery()
    )
    group = [per_seed.c[k] for k in LEADERBOARD_GROUP]
    other, other_job = aliased(Run), aliased(Job)
    best = (select(other.id).join(other_job, other_job.run_id == other.id)
            .where(other_job.state == JobState.SUCCEEDED, other.rmse.is_not(None), other.kind == "localization",
                   *[getattr(other, k) == per_seed.c[k] for k in LEADERBOARD_GROUP])
            .order_by(other.rmse, other.id).limit(1).correlate(per_seed).scalar_subquery())
    stats = (
        select(*group, func.sum(per_seed.c.runs).label("runs"), func.count(per_seed.c.seed).label("seeds"),
               func.sum(per_seed.c.total).label("total"), func.sum(per_seed.c.squares).label("squares"),
               func.min(per_seed.c.least).label("least"), func.max(per_seed.c.most).label("most"),
               func.sum(per_seed.c.beacons).label("beacons"), func.sum(per_seed.c.counted).label("counted"),
               best.label("best_id"))
        .group_by(*group).subquery()
    )
    query = (
        select(MapRecord.name, *[stats.c[k] for k in LEADERBOARD_GROUP], stats.c.runs, stats.c.seeds, stats.c.total,
               stats.c.squares, stats.c.least, stats.c.most, stats.c.beacons, stats.c.counted, Run.id, Run.rmse,
               Run.max_error, Run.num_beacons, Run.spec, Run.metrics)
        .join(Run, Run.id == stats.c.best_id).join(MapRecord, MapRecord.id == stats.c.map_id)
    )
    rows = []
    n = len(LEADERBOARD_GROUP)
    for r in session.execute(query):
        name, group_values = r[0], r[1:1 + n]
        runs, seeds, total, squares, least, most, beacons, counted = r[1 + n:9 + n]
        scale = 1.0
        if most > high or 0 < least < low:
            value = cast(Run.rmse, Numeric) if exact else Run.rmse / most
            scale = 1.0 if exact else most
            total, squares = session.execute(
                select(func.sum(value), func.sum(value * value)).join(Job, Job.run_id == Run.id)
                .where(*conditions, *[k == v for k, v in zip(keys, group_values, strict=True)])).one()
        rows.append((name, *group_values[1:], int(runs), seeds, scale, total, squares,
                     float(beacons) / int(counted) if counted else None, *r[9 + n:]))
    # the mean (at most the largest RMSE) last: sorted here, where each group's scale is known;
    # each row: name, the group's columns but the map, runs, seeds, scale, total, ...
    runs_at = n

    def order(row):
        runs, scale, total = row[runs_at], row[runs_at + 2], row[runs_at + 3]
        return (row[0], *((v is None, v) for v in row[1:5]), scale * (float(total) / runs))

    rows.sort(key=order)
    return rows


def leaderboard_row(r) -> LeaderboardRow:
    (name, propagation, channels, preset, protocol, method, config, runs, seeds, scale, total, squares, beacons,
     run_id, rmse, max_error, num_beacons, spec, metrics) = r
    # total and squares are of rmse / scale (leaderboard), exact numerics or at most
    # runs: worked in decimals, so no step overflows; the mean and std are at most the
    # largest RMSE, a finite float
    with localcontext() as ctx:
        ctx.prec = 60
        scale, total, squares = (Decimal(v) if not isinstance(v, Decimal) else v for v in (scale, total, squares))
        mean = float(scale * total / runs)
        std = float(scale * (max(squares - total * total / runs, Decimal(0)) / (runs - 1)).sqrt()) if runs > 1 else None
    return LeaderboardRow(map=name, propagation=propagation, channels=channels, training_preset=preset,
                          protocol=protocol, method=method, runs=runs, seeds=seeds, rmse_mean=mean, rmse_std=std,
                          num_beacons_mean=None if beacons is None else float(beacons), best_run_id=run_id,
                          best_rmse=rmse, best_max_error=max_error, best_num_beacons=num_beacons,
                          config_key=config or "", settings=shared_settings(spec),
                          chance_rmse=_chance(metrics))


def _chance(metrics: dict | None) -> float | None:
    """The row's chance reference: its best run's (one configuration: one map and protocol)."""
    value = (metrics or {}).get("chance_rmse")
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def shared_settings(spec: dict | None) -> dict:
    """What every run of a row shares beyond its columns: the settings of its (one)
    configuration that differ from its preset's defaults."""
    shown = {"map", "channels", "propagation.preset", "preset", "training.preset", "kind"}
    try:
        return {k: v for k, v in distinguishing_settings(spec or {}).items() if k not in shown}
    except Exception:  # noqa: BLE001 (a stored spec this version no longer parses: nothing to add)
        return {}


class LeaderboardCache:
    """The leaderboard grouped once per version of the results, for the API and the page (one
    per app: ``app.state.leaderboard``). At 100,000 runs the grouping takes 150 ms on SQLite,
    and only a job that succeeds or a run deleted changes it: the ``results`` counter, bumped
    in the very transaction of each (``service.counters``), is the version, so a deletion
    and a completion that leave the succeeded jobs' count and id sum as they were still move
    it (they once did not: a deleted run stayed best)."""

    def __init__(self, size: int = 32):
        self.size, self.items, self.lock = size, {}, threading.Lock()

    def rows(self, session, map_ref: str | None = None, propagation: str | None = None,
             channels: int | None = None) -> list[LeaderboardRow]:
        version = counters.value(session)
        key = (map_ref, propagation, channels, version)
        with self.lock:
            if key in self.items:
                return self.items[key]
        rows = [leaderboard_row(r) for r in leaderboard(session, map_ref=map_ref, propagation=propagation,
                                                              channels=channels)]
        with self.lock:
            self.items = {k: v for k, v in self.items.items() if k[-1] == version and k != key}
            if len(self.items) < self.size:
                self.items[key] = rows
        return rows
