from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import text

from beaconlib import spec_json_schema
from service import crud
from service.api import links
from service.api.deps import SessionDep, Text
from service.auth import ReadAccess
from service.edge import StrictRoute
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


@router.get("/leaderboard", response_model=list[LeaderboardRow], summary="The best run of each method",
            responses={**links.READ, **links.errors((404, "no map with the name or id given as map")),
                       **links.PARAMETERS})
def leaderboard(session: SessionDep, _: ReadAccess, map: Text = None, propagation: Text = None,
                channels: Annotated[int | None, Query(ge=1, le=64)] = None):
    """For each (map, propagation, channels), the succeeded ``localization`` run with the lowest
    RMSE of each method: the paper's tables, kept up to date. ``map`` (a name or an id),
    ``propagation`` and ``channels`` filter the rows."""
    rows = crud.leaderboard(session, map_ref=map, propagation=propagation, channels=channels)
    return [LeaderboardRow(map=r[0], propagation=r[1], channels=r[2], method=r[3], run_id=r[4], rmse=r[5],
                           max_error=r[6], num_beacons=r[7]) for r in rows]
