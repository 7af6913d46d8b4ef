from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import text

from beaconlib import spec_json_schema
from service import crud
from service.api.deps import SessionDep, Text
from service.auth import ReadAccess
from service.edge import StrictRoute
from service.schemas import LeaderboardRow

health = APIRouter(tags=["misc"], route_class=StrictRoute)  # outside the API prefix
router = APIRouter(tags=["misc"], route_class=StrictRoute)


@health.get("/healthz")
def healthz(session: SessionDep):
    session.execute(text("SELECT 1"))
    return {"status": "ok", "database": session.get_bind().dialect.name}


@router.get("/schemas/experiment")
def experiment_schema():
    return spec_json_schema()


@router.get("/leaderboard", response_model=list[LeaderboardRow])
def leaderboard(session: SessionDep, _: ReadAccess, map: Text = None, propagation: Text = None,
                channels: Annotated[int | None, Query(ge=1, le=64)] = None):
    rows = crud.leaderboard(session, map_ref=map, propagation=propagation, channels=channels)
    return [LeaderboardRow(map=r[0], propagation=r[1], channels=r[2], method=r[3], run_id=r[4], rmse=r[5],
                           max_error=r[6], num_beacons=r[7]) for r in rows]
