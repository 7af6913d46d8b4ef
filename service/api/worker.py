"""The worker protocol: claim, heartbeat, artifact upload, complete, fail, release."""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Header, HTTPException, Request, Response
from fastapi.responses import JSONResponse
from sqlalchemy import bindparam, select
from starlette.concurrency import run_in_threadpool

from service import crud, queue
from service.api.deps import DbId, SessionDep, SettingsDep, StoreDep
from service.artifacts import ArtifactError, content_type, validate_name
from service.auth import WorkerAccess
from service.clock import aware
from service.models import Artifact, Job, MapRecord, Run
from service.schemas import (
    ArtifactOut,
    ClaimIn,
    ClaimOut,
    CompleteIn,
    FailIn,
    HeartbeatIn,
    HeartbeatOut,
    WorkerIn,
    WorkerMapOut,
)

router = APIRouter(prefix="/api/v1/worker", tags=["worker"])
CHECKPOINT = "checkpoint.pt"


def _lost(exc: queue.LeaseLost) -> HTTPException:
    return HTTPException(409, str(exc))


def _claim_details_statement():
    checkpoint = (select(Artifact.id).where(Artifact.run_id == Run.id, Artifact.name == CHECKPOINT)
                  .exists().label("has_checkpoint"))
    return (select(Run.spec, Run.map_id, MapRecord.created_at, checkpoint)
            .join(MapRecord, MapRecord.id == Run.map_id).where(Run.id == bindparam("run_id")))


_CLAIM_DETAILS = _claim_details_statement()


@router.post("/claim", response_model=ClaimOut, responses={204: {"description": "no job available"}})
def claim(body: ClaimIn, request: Request, _: WorkerAccess):
    # the queue's hot path: one thread-pool hop (the session is opened here, not by a
    # generator dependency), two statements, the map by reference (workers cache it by id
    # and version), and the reply serialised directly rather than re-validated
    state = request.app.state
    settings = state.settings
    # expired leases are swept at most once per expiry interval by claims (and by the
    # service's own periodic task), not by every claim
    due = time.monotonic() - getattr(state, "last_claim_sweep", 0.0) >= settings.expiry_check_seconds
    if due:
        state.last_claim_sweep = time.monotonic()
    with state.db.session() as session:
        job = queue.claim(session, worker_id=body.worker_id, capabilities=body.capabilities,
                          lease_seconds=settings.lease_seconds, check_expired=due)
        if job is None:
            return Response(status_code=204)
        run = session.connection().execute(_CLAIM_DETAILS, {"run_id": job.run_id}).one()
    return JSONResponse({
        "job_id": job.job_id, "run_id": job.run_id, "attempt": job.attempt, "spec": run.spec,
        "map_id": run.map_id, "map_version": map_version(run.created_at),
        "lease_expires_at": aware(job.lease_expires_at).isoformat(), "lease_seconds": settings.lease_seconds,
        "checkpoint": CHECKPOINT if run.has_checkpoint else None,
    })


@router.get("/maps/{map_id}", response_model=WorkerMapOut)
def worker_map(map_id: DbId, session: SessionDep, _: WorkerAccess):
    """A claimed job's map in the JSON map format, with the version the claim named."""
    record = session.get(MapRecord, map_id)
    if record is None:
        raise HTTPException(404, "no such map")
    return WorkerMapOut(map_id=record.id, map_version=map_version(record.created_at), map=crud.map_payload(record))


def map_version(created_at) -> str:
    # maps are immutable; an id reused after a delete comes with a new creation time
    return aware(created_at).isoformat()


@router.post("/jobs/{job_id}/heartbeat", response_model=HeartbeatOut)
def heartbeat(job_id: DbId, body: HeartbeatIn, session: SessionDep, settings: SettingsDep, _: WorkerAccess):
    try:
        job = queue.heartbeat(session, job_id=job_id, worker_id=body.worker_id, progress=body.progress,
                              lease_seconds=settings.lease_seconds)
    except queue.LeaseLost as exc:
        raise _lost(exc) from None
    crud.add_metrics(session, run_id=job.run_id, points=[m.model_dump() for m in body.metrics])
    return HeartbeatOut(cancel_requested=job.cancel_requested, lease_expires_at=aware(job.lease_expires_at))


@router.put("/jobs/{job_id}/artifacts/{name}", response_model=ArtifactOut, status_code=201)
async def upload_artifact(
    job_id: DbId, name: str, request: Request, _: WorkerAccess,
    worker_id: Annotated[str, Header(alias="X-Worker-Id")],
    checksum: Annotated[str | None, Header(alias="X-Checksum-Sha256")] = None,
):
    app = request.app
    try:
        validate_name(name)
    except ArtifactError as exc:
        raise HTTPException(422, [{"loc": ["path", "name"], "msg": str(exc), "type": "value_error"}]) from None
    # database work runs in the thread pool: a blocked event loop would stall every request
    try:
        run_id = await run_in_threadpool(_held_run_id, app.state.db, job_id, worker_id)
    except queue.LeaseLost as exc:
        raise _lost(exc) from None
    length = request.headers.get("content-length")
    limit = app.state.settings.max_artifact_bytes
    if length and length.isdigit() and int(length) > limit:
        raise HTTPException(413, f"artifact larger than the limit of {limit} bytes")
    try:
        sha, size = await app.state.store.save_stream(request.stream(), limit, checksum)
    except ArtifactError as exc:
        raise HTTPException(413 if "limit" in str(exc) else 422, str(exc)) from None
    try:
        return await run_in_threadpool(_record_artifact, app.state.db, job_id, worker_id, run_id, name, sha, size)
    except queue.LeaseLost as exc:
        raise _lost(exc) from None


def _held_run_id(db, job_id: int, worker_id: str) -> int:
    with db.session() as session:
        return queue.held_job(session, job_id, worker_id).run_id


def _record_artifact(db, job_id, worker_id, run_id, name, sha, size) -> ArtifactOut:
    with db.session() as session:
        queue.held_job(session, job_id, worker_id)
        artifact = crud.put_artifact(session, run_id=run_id, name=name, sha256=sha, size=size,
                                     content_type=content_type(name))
        return ArtifactOut(name=artifact.name, size=artifact.size, sha256=artifact.sha256,
                           content_type=artifact.content_type, created_at=aware(artifact.created_at))


@router.get("/jobs/{job_id}/checkpoint")
def download_checkpoint(job_id: DbId, session: SessionDep, store: StoreDep, _: WorkerAccess,
                        worker_id: Annotated[str, Header(alias="X-Worker-Id")]):
    from fastapi.responses import FileResponse

    try:
        run_id = queue.held_job(session, job_id, worker_id).run_id
    except queue.LeaseLost as exc:
        raise _lost(exc) from None
    artifact = session.scalar(select(Artifact).where(Artifact.run_id == run_id, Artifact.name == CHECKPOINT))
    if artifact is None:
        raise HTTPException(404, "no checkpoint for this job")
    return FileResponse(store.path(artifact.sha256), media_type="application/octet-stream")


@router.post("/jobs/{job_id}/complete", status_code=204)
def complete(job_id: DbId, body: CompleteIn, session: SessionDep, _: WorkerAccess):
    try:
        job = queue.finish(session, job_id=job_id, worker_id=body.worker_id, state="succeeded")
    except queue.LeaseLost as exc:
        raise _lost(exc) from None
    crud.store_result(session, run=session.get(Run, job.run_id), result=body.result)
    return Response(status_code=204)


@router.post("/jobs/{job_id}/fail", status_code=204)
def fail(job_id: DbId, body: FailIn, session: SessionDep, _: WorkerAccess):
    try:
        queue.fail(session, job_id=job_id, worker_id=body.worker_id, error=body.error, retryable=body.retryable)
    except queue.LeaseLost as exc:
        raise _lost(exc) from None
    return Response(status_code=204)


@router.post("/jobs/{job_id}/release", status_code=204)
def release(job_id: DbId, body: WorkerIn, session: SessionDep, _: WorkerAccess):
    try:
        queue.release(session, job_id=job_id, worker_id=body.worker_id)
    except queue.LeaseLost as exc:
        raise _lost(exc) from None
    return Response(status_code=204)


@router.get("/jobs/{job_id}", include_in_schema=False)
def job_state(job_id: DbId, session: SessionDep, _: WorkerAccess):
    job = session.get(Job, job_id)
    if job is None:
        raise HTTPException(404, "no such job")
    return {"state": job.state, "attempts": job.attempts}
