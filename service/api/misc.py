from __future__ import annotations

from fastapi import APIRouter, Request
from sqlalchemy import text

from beaconlib import spec_json_schema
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
    return request.app.state.leaderboard.rows(session, map, propagation, channels)  # service.leaderboard
