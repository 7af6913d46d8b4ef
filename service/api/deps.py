from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, Request
from sqlalchemy.orm import Session

from beaconlib import protocol
from service.artifacts import ArtifactStore
from service.db import Database
from service.params import DbId, Offset, Text, upload_slot  # noqa: F401 (the routers' names, defined there)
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


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
UploadSlot = Depends(upload_slot, scope="function")
SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[ArtifactStore, Depends(get_store)]
DatabaseDep = Annotated[Database, Depends(get_database)]
# the proof of a lease: the token the claim returned (the worker id is only a label)
LeaseToken = Annotated[str, Header(alias=protocol.LEASE_HEADER, min_length=1, max_length=200)]

