from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from sqlalchemy.orm import Session

from service.artifacts import ArtifactStore
from service.models import MAX_ID
from service.settings import Settings


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.db.session() as session:
        yield session


# async (they do no I/O): FastAPI runs a sync dependency in the thread pool, a hop per request
async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> ArtifactStore:
    return request.app.state.store


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[ArtifactStore, Depends(get_store)]

DbId = Annotated[int, Path(ge=1, le=MAX_ID)]
# a page offset the databases can bind (SQLite integers are 64-bit; nobody pages that far)
Offset = Annotated[int, Query(ge=0, le=10_000_000)]
