"""The FastAPI application."""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import threading
import time
from contextlib import asynccontextmanager

from fastapi import APIRouter, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, IntegrityError, StatementError
from starlette.middleware.body_limit import RequestBodyLimitMiddleware

from service import queries, queue, survey_files
from service.api import API_PREFIX, datasets, experiments, maps, misc, runs, worker
from service.artifacts import ArtifactStore, BuiltFiles
from service.auth import Authenticate, check_route_scopes
from service.db import Database
from service.docs import add_docs
from service.edge import BodyDeadline, RejectNul, validation_error
from service.errors import ServiceError
from service.leaderboard import LeaderboardCache
from service.logs import configure_logging, event, service_started
from service.migrate import upgrade
from service.pages import install as install_pages
from service.ratelimit import Buckets
from service.render import PngCache
from service.settings import Settings, get_settings
from service.text import ShownJSONResponse

log = logging.getLogger("beacon.service")  # the events' logger (service.logs)


async def _maintain(app: FastAPI) -> None:
    """Expired leases go back to the queue even when no worker is claiming; SQLite's planner
    statistics are refreshed now and then."""
    settings, db = app.state.settings, app.state.db
    analysed = collected = time.monotonic()
    while True:
        await asyncio.sleep(settings.expiry_check_seconds)
        try:
            await asyncio.to_thread(_expire_once, db)
            if time.monotonic() - analysed >= settings.statistics_refresh_seconds:
                analysed = time.monotonic()
                await asyncio.to_thread(db.refresh_statistics)
            if time.monotonic() - collected >= settings.artifact_gc_seconds:
                collected = time.monotonic()
                await asyncio.to_thread(collect_artifacts, db, app.state.store, settings.artifact_gc_grace_seconds)
        except Exception:  # a transient database error must not stop the loop
            log.exception("queue maintenance failed")


def _expire_once(db: Database) -> None:
    with db.session() as session:
        queue.requeue_expired(session)  # each job it moves logged


def collect_artifacts(db: Database, store: ArtifactStore, grace_seconds: float) -> int:
    """Delete artifact files no row references (an overwritten checkpoint's old bytes)."""

    def referenced() -> set[str]:
        with db.session() as session:
            return queries.artifacts.referenced_digests(session)

    deleted = store.collect(referenced, grace_seconds)
    # a pass that deleted nothing is a debug line: one every artifact_gc_seconds otherwise
    event("artifacts.collected", logging.INFO if deleted else logging.DEBUG, deleted=deleted,
          grace_seconds=grace_seconds)
    return deleted


DATASET_UPLOAD = f"{API_PREFIX}/datasets"


class BodyLimit:
    """Caps request bodies on the bytes actually read, chunked ones included (Starlette's
    limiter counts what the app receives): ``max_bytes`` in general, ``max_artifact_bytes``
    for artifact uploads and survey dataset uploads (the real tetam set is a 44 MB archive)."""

    def __init__(self, app, max_bytes: int, max_artifact_bytes: int):
        self.small = RequestBodyLimitMiddleware(app, max_body_size=max_bytes)
        self.large = RequestBodyLimitMiddleware(app, max_body_size=max_artifact_bytes)

    async def __call__(self, scope, receive, send):
        large = scope["type"] == "http" and ("/artifacts/" in scope["path"] or scope["path"] == DATASET_UPLOAD)
        return await (self.large if large else self.small)(scope, receive, send)


def _problem(status: int, detail: str) -> JSONResponse:
    return ShownJSONResponse({"detail": detail}, status_code=status)


# the API's areas, each a router whose paths are relative to the one API prefix
AREAS = (misc.router, maps.router, datasets.router, experiments.router, runs.router, worker.router,
         datasets.worker_router)


def api_router() -> APIRouter:
    api = APIRouter(prefix=API_PREFIX)
    for router in AREAS:
        api.include_router(router)
    return api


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
        service_started(settings)
        try:
            yield
        finally:
            task.cancel()
            survey_files.remove_scratch(app.state.scratch)  # what uploads in flight had written
            app.state.db.dispose()
            event("service.stopped", pid=os.getpid())

    # docs_url=None, redoc_url=None: FastAPI's pages load their scripts from a CDN; add_docs
    # serves the same pages with the scripts from an installed package (service.docs)
    # ShownJSONResponse: every JSON field served carries no raw control character (service.text)
    app = FastAPI(title="Beacon Lab", version="0.1.0", lifespan=lifespan, docs_url=None, redoc_url=None,
                  default_response_class=ShownJSONResponse,
                  generate_unique_id_function=lambda route: route.name,  # operation ids the links name
                  description="Experiment tracking and job queue for beacon placement and localization.")
    app.state.settings = settings
    app.state.db = Database(settings.database_url)
    app.state.store = ArtifactStore(settings.artifact_dir)
    # uploads unpack here; a killed process's folder is removed when the next one starts
    app.state.scratch = survey_files.prepare_scratch(settings.artifact_dir / ".scratch")
    app.state.upload_slots = threading.BoundedSemaphore(settings.max_concurrent_uploads)
    app.state.pictures = PngCache()
    # experiment recordings, built once per state of their runs (service.pages.experiments)
    app.state.recordings = BuiltFiles(settings.artifact_dir / ".recordings", ".rrd")
    app.state.leaderboard = LeaderboardCache()  # the API's and the page's (service.leaderboard)
    if settings.anonymous_read:  # what an anonymous reader may spend (service.ratelimit)
        app.state.anonymous_limit = Buckets(settings.anonymous_burst, settings.anonymous_per_second)
    if not settings.tokens and not settings.anonymous_read:
        log.warning("no BEACON_TOKENS configured: every authenticated endpoint will refuse requests")

    # outermost last: who is asking (before any body byte is read), then the body's deadlines
    # and size, then NUL bytes in the path or query
    app.add_middleware(RejectNul)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes, max_artifact_bytes=settings.max_artifact_bytes)
    app.add_middleware(BodyDeadline, idle=settings.body_idle_seconds, deadline=settings.body_deadline_seconds)
    app.add_middleware(Authenticate, token_hashes=settings.token_hashes(), anonymous_read=settings.anonymous_read)
    app.add_exception_handler(RequestValidationError, validation_error)

    # the service's own errors, each rendered with its class's status (service.errors)
    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError):
        if exc.status >= 500:
            log.error("%s on %s %s: %s", type(exc).__name__, request.method, request.url.path, exc)
        return ShownJSONResponse({"detail": exc.detail}, status_code=exc.status, headers=exc.headers)

    # A write is acknowledged only once committed (the session commits before the response,
    # see deps.get_session); a commit the database refuses is answered here, never as a 2xx.
    @app.exception_handler(IntegrityError)
    async def integrity_error(request: Request, exc: IntegrityError):
        log.warning("constraint refused on %s %s: %s", request.method, request.url.path, exc.orig)
        return _problem(409, "the request conflicts with stored data (a constraint refused it)")

    @app.exception_handler(DataError)
    async def data_error(request: Request, exc: DataError):
        return _problem(422, "a value does not fit its column (out of range or not storable)")

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception):
        if isinstance(exc, StatementError) and isinstance(exc.orig, (OverflowError, ValueError)):
            return _problem(422, "a value does not fit its column (out of range or not storable)")
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return _problem(500, "internal server error")

    # on the routers' own routes, whatever this FastAPI's inclusion makes of app.routes
    check_route_scopes(misc.health.routes)
    for router in AREAS:
        check_route_scopes(router.routes, prefix=API_PREFIX)
    app.include_router(misc.health)
    app.include_router(api_router())
    add_docs(app)
    install_pages(app)  # the pages under /ui (service.pages)
    return app


def create_served_app() -> FastAPI:
    """The app one of several server processes runs: ``beacon-service serve`` migrated first
    and chose the log level (``BEACON_LOG_LEVEL`` / ``BEACON_LOG_JSON``)."""
    configure_logging(os.environ.get("BEACON_LOG_LEVEL") or "info", bool(os.environ.get("BEACON_LOG_JSON")))
    return create_app(get_settings(), migrate=False)
