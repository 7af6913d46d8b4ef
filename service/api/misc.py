from __future__ import annotations

import threading
from decimal import Decimal, localcontext

from fastapi import APIRouter, Request
from sqlalchemy import text

from beaconlib import distinguishing_settings, spec_json_schema
from service import counters, crud
from service.api import links
from service.api.deps import SessionDep, Text
from service.auth import ReadAccess
from service.edge import StrictRoute
from service.params import ChannelFilter
from service.schemas import LeaderboardRow

health = APIRouter(tags=["misc"], route_class=StrictRoute)  # outside the API prefix
router = APIRouter(tags=["misc"], route_class=StrictRoute)


@health.get("/healthz", summary="Check the service and its database", responses=links.PUBLIC)
def healthz(session: SessionDep):
    """``{"status": "ok", "database": "sqlite" | "postgresql"}`` once the database answered a
    query; public (no token needed). A database that does not answer is a 500."""
    session.execute(text("SELECT 1"))
    return {"status": "ok", "database": session.get_bind().dialect.name}


@router.get("/schemas/experiment", summary="The experiment spec's JSON Schema", responses=links.PUBLIC)
def experiment_schema():
    """The JSON Schema of an experiment's ``spec`` (what ``POST /api/v1/experiments`` takes
    as ``spec``), for editors and clients; public (no token needed)."""
    return spec_json_schema()


@router.get("/leaderboard", response_model=list[LeaderboardRow], summary="Each method's RMSE over seeds, per set-up",
            responses={**links.READ, **links.errors((404, "no map with the name or id given as map")),
                       **links.PARAMETERS})
def leaderboard(request: Request, session: SessionDep, _: ReadAccess, map: Text = None, propagation: Text = None,
                channels: ChannelFilter = None):
    """For each set-up (map, propagation, channels, training preset, evaluation protocol) and
    method: the mean and standard deviation of the RMSE over its succeeded ``localization``
    runs, how many runs and seeds that is, and the best single run as its own columns. Runs
    of different presets or protocols are never mixed in one row. ``map`` (a name or an id),
    ``propagation`` and ``channels`` filter the rows."""
    return request.app.state.leaderboard.rows(session, map, propagation, channels)


def leaderboard_row(r) -> LeaderboardRow:
    (name, propagation, channels, preset, protocol, method, config, runs, seeds, scale, total, squares, beacons,
     run_id, rmse, max_error, num_beacons, spec) = r
    # total and squares are of rmse / scale (crud.leaderboard), exact numerics or at most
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
                          config_key=config or "", settings=shared_settings(spec))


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
        rows = [leaderboard_row(r) for r in crud.leaderboard(session, map_ref=map_ref, propagation=propagation,
                                                              channels=channels)]
        with self.lock:
            self.items = {k: v for k, v in self.items.items() if k[-1] == version and k != key}
            if len(self.items) < self.size:
                self.items[key] = rows
        return rows
