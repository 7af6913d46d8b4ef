"""The FastAPI application."""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from service import queue
from service.api import experiments, maps, misc, runs, worker
from service.artifacts import ArtifactStore
from service.db import Database
from service.migrate import upgrade
from service.settings import Settings, get_settings

log = logging.getLogger("beacon.service")


async def _maintain(app: FastAPI) -> None:
    """Expired leases go back to the queue even when no worker is claiming; SQLite's planner
    statistics are refreshed now and then."""
    settings, db = app.state.settings, app.state.db
    analysed = time.monotonic()
    while True:
        await asyncio.sleep(settings.expiry_check_seconds)
        try:
            await asyncio.to_thread(_expire_once, db)
            if time.monotonic() - analysed >= settings.statistics_refresh_seconds:
                analysed = time.monotonic()
                await asyncio.to_thread(db.refresh_statistics)
        except Exception:  # a transient database error must not stop the loop
            log.exception("queue maintenance failed")


def _expire_once(db: Database) -> None:
    with db.session() as session:
        queue.requeue_expired(session)


class BodyLimit:
    """Refuses request bodies over ``max_bytes`` by their Content-Length (artifact uploads
    have their own, streamed limit). Plain ASGI: it sits on every request, including claims."""

    def __init__(self, app, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and "/artifacts/" not in scope["path"]:
            for key, value in scope["headers"]:
                if key == b"content-length" and value.isdigit() and int(value) > self.max_bytes:
                    response = JSONResponse({"detail": f"request body larger than {self.max_bytes} bytes"}, 413)
                    return await response(scope, receive, send)
        return await self.app(scope, receive, send)


def create_app(settings: Settings | None = None, *, migrate: bool = True) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if migrate:
            await asyncio.to_thread(upgrade, settings.database_url)
        await asyncio.to_thread(app.state.db.refresh_statistics)
        # what is loaded by now (modules, the app, pydantic schemas) lives as long as the
        # process: out of the collector's sight, a full collection no longer walks it and
        # stalls a request for tens of milliseconds
        gc.freeze()
        task = asyncio.create_task(_maintain(app))
        try:
            yield
        finally:
            task.cancel()
            app.state.db.dispose()

    app = FastAPI(title="Beacon Lab", version="0.1.0", lifespan=lifespan,
                  description="Experiment tracking and job queue for beacon placement and localization.")
    app.state.settings = settings
    app.state.db = Database(settings.database_url)
    app.state.store = ArtifactStore(settings.artifact_dir)
    app.state.token_hashes = settings.token_hashes()
    if not settings.tokens and not settings.anonymous_read:
        log.warning("no BEACON_TOKENS configured: every authenticated endpoint will refuse requests")

    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "internal server error"}, status_code=500)

    for router in (misc.router, maps.router, experiments.router, runs.router, worker.router):
        app.include_router(router)
    return app


def create_served_app() -> FastAPI:
    """The app one of several server processes runs: ``beacon-service serve`` migrated first."""
    return create_app(get_settings(), migrate=False)
