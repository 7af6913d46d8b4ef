from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, Path, Query, Request
from pydantic import BeforeValidator
from sqlalchemy.orm import Session

from beaconlib import protocol
from service.artifacts import ArtifactStore
from service.db import Database
from service.errors import Busy
from service.models import MAX_ID
from service.settings import Settings


def get_session(request: Request) -> Iterator[Session]:
    """One transaction per request, committed when the endpoint returns and before the
    response is sent (``scope="function"``): a 2xx means the write is durable and visible to
    the next request on any connection; a commit that fails becomes the error response."""
    with request.app.state.db.session() as session:
        yield session


# async (they do no I/O): FastAPI runs a sync dependency in the thread pool, a hop per request
async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> ArtifactStore:
    return request.app.state.store


async def get_database(request: Request) -> Database:
    """The database itself, for a route that opens its own short transactions: an upload
    reads and checks its files with no session open (a SQLite session holds the write lock
    from its first statement), then writes in one."""
    return request.app.state.db


def upload_slot(request: Request) -> Iterator[None]:
    """One of the process's ``max_concurrent_uploads`` slots for an upload's read, held until
    the route returns; none free is a 503 (``Busy``) at once."""
    slots = request.app.state.upload_slots
    if not slots.acquire(blocking=False):
        raise Busy(f"{request.app.state.settings.max_concurrent_uploads} uploads are being read; retry shortly")
    try:
        yield
    finally:
        slots.release()


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
UploadSlot = Depends(upload_slot, scope="function")
SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[ArtifactStore, Depends(get_store)]
DatabaseDep = Annotated[Database, Depends(get_database)]
# the proof of a lease: the token the claim returned (the worker id is only a label)
LeaseToken = Annotated[str, Header(alias=protocol.LEASE_HEADER, min_length=1, max_length=200)]

def _digits(value):
    """An id in a path is its digits alone: ``1.0``, ``+1`` or ``1e0`` name no run (lax
    integer parsing would take them for run 1)."""
    if isinstance(value, str) and not value.isascii() or isinstance(value, str) and not value.isdigit():
        raise ValueError("an id is a positive whole number written in digits alone")
    return value


DbId = Annotated[int, BeforeValidator(_digits), Path(ge=1, le=MAX_ID)]
# a page offset the databases can bind (SQLite integers are 64-bit; nobody pages that far)
Offset = Annotated[int, Query(ge=0, le=10_000_000)]
# free-text filters: a name or label is at most 200 characters in every column
Text = Annotated[str | None, Query(max_length=200)]
