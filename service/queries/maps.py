"""Maps: create, find by name or id, delete (unused ones only), list as rows of counts."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from beaconlib import FloorPlan, from_dict
from service.clock import now
from service.errors import Conflict, NotFound
from service.models import MAX_ID, MapRecord, Run


def map_payload(record: MapRecord) -> dict:
    """The JSON map format, as a worker needs it."""
    sites = {"nx": record.site_grid[0], "ny": record.site_grid[1]} if record.site_grid else record.sites
    return {"name": record.name, "width": record.width, "height": record.height,
            "walls": record.walls, "sites": sites}


def plan_of(record: MapRecord) -> FloorPlan:
    return from_dict(map_payload(record))


def create(session: Session, *, plan: FloorPlan) -> MapRecord:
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


def resolve(session: Session, *, ref: str) -> MapRecord:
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


def get(session: Session, *, map_id: int) -> MapRecord:
    return NotFound.unless(session.get(MapRecord, map_id), f"map {map_id}")


def exists(session: Session, *, map_id: int) -> bool:
    return session.scalar(select(MapRecord.id).where(MapRecord.id == map_id)) is not None


def names(session: Session, *, limit: int = 500) -> list[str]:
    """Map names in order (a filter's choices)."""
    return list(session.scalars(select(MapRecord.name).order_by(MapRecord.name).limit(limit)))


def delete(session: Session, *, ref: str) -> None:
    record = resolve(session, ref=ref)
    if record.builtin:
        raise Conflict("built-in maps cannot be deleted")
    if session.scalar(select(Run.id).where(Run.map_id == record.id).limit(1)) is not None:
        raise Conflict("the map is used by runs")
    session.delete(record)


@dataclass(frozen=True)
class MapRow:
    """A map as a listing shows it: its counts, never its walls (the API's summary, the maps
    page's row; the picture is drawn apart, ``plan.png``)."""

    id: int
    name: str
    width: float
    height: float
    builtin: bool
    walls: int
    sites: int
    created_at: datetime | None = None

    @classmethod
    def of(cls, record: MapRecord) -> MapRow:
        return cls(record.id, record.name, record.width, record.height, record.builtin, len(record.walls),
                   len(record.sites), record.created_at)


def page(session: Session, *, limit: int, offset: int) -> tuple[list[MapRow], int]:
    """Maps by id, built-in ones included, and how many there are; the walls and sites
    counted in the database (a listing of maps with 10,000 walls reads no wall)."""
    total = session.scalar(select(func.count()).select_from(MapRecord))
    rows = session.execute(select(MapRecord.id, MapRecord.name, MapRecord.width, MapRecord.height, MapRecord.builtin,
                                  func.json_array_length(MapRecord.walls), func.json_array_length(MapRecord.sites),
                                  MapRecord.created_at)
                           .order_by(MapRecord.id).limit(limit).offset(offset)).all()
    return [MapRow(*r[:5], walls=r[5] or 0, sites=r[6] or 0, created_at=r[7]) for r in rows], total
