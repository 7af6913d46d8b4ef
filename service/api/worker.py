"""The worker protocol: claim, heartbeat, artifact upload, complete, fail, release.

A claim hands out a lease token; every call about that job must carry it (``X-Lease-Token``).
Without it — or with the token of an earlier attempt — the answer is 409, whatever the
``worker_id`` says. The bodies are ``beaconlib.protocol``'s models, which the worker's
client builds its calls with."""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Header, Request, Response
from fastapi.responses import FileResponse
from pydantic import ValidationError
from sqlalchemy import bindparam, select
from starlette.concurrency import run_in_threadpool

from beaconlib import parse_spec, protocol, validate_result
from service import metric_points, queries, queue
from service.api import links
from service.api.deps import DbId, LeaseToken, SessionDep, SettingsDep, StoreDep
from service.api.views import artifact_out
from service.artifacts import NAME_LOC, content_type, validate_checksum, validate_name
from service.auth import WorkerAccess
from service.clock import aware
from service.edge import StrictRoute
from service.errors import ArtifactError, Invalid, NotFound, PayloadTooLarge
from service.models import Artifact, MapRecord, Run
from service.schemas import ArtifactOut

router = APIRouter(prefix="/worker", tags=["worker"], route_class=StrictRoute)


def _claim_details_statement():
    checkpoint = (select(Artifact.sha256).where(Artifact.run_id == Run.id, Artifact.name == protocol.CHECKPOINT_FILE)
                  .scalar_subquery().label("checkpoint_sha256"))
    return (select(Run.spec, Run.map_id, MapRecord.created_at, checkpoint)
            .join(MapRecord, MapRecord.id == Run.map_id).where(Run.id == bindparam("run_id")))


_CLAIM_DETAILS = _claim_details_statement()


@router.post(
    protocol.CLAIM_ROUTE,
    response_model=protocol.GroupClaim,
    summary="Claim the next job (or a group of them)",
    responses={**links.CLAIM, 204: {"description": "no job available"}, **links.WORKER, **links.BODY},
)
def claim(body: protocol.ClaimRequest, request: Request, _: WorkerAccess):
    """Take the best queued job this worker can run; with ``max_jobs`` > 1, also up to
    ``max_jobs - 1`` queued jobs of the same sweep that can train with it as one model (its
    group key), in ``group``. Every claimed job has its own lease: its ``lease_token`` is the
    only proof of it — keep it private and send it as ``X-Lease-Token``."""
    # the queue's hot path: one thread-pool hop (the session is opened here, not by a
    # generator dependency), two statements for one job (three for a group), the map by
    # reference (workers cache it by id and version), and the reply serialised directly
    # rather than re-validated
    state = request.app.state
    settings = state.settings
    # expired leases are swept at most once per expiry interval by claims (and by the
    # service's own periodic task), not by every claim
    due = time.monotonic() - getattr(state, "last_claim_sweep", 0.0) >= settings.expiry_check_seconds
    if due:
        state.last_claim_sweep = time.monotonic()
    with state.db.session() as session:  # committed when the block ends, before the reply
        jobs = queue.claim_group(session, worker_id=body.worker_id, capabilities=body.capabilities,
                                 lease_seconds=settings.lease_seconds, max_jobs=body.max_jobs, check_expired=due)
        if not jobs:
            return Response(status_code=204)
        claimed = [_claim_reply(job, session.connection().execute(_CLAIM_DETAILS, {"run_id": job.run_id}).one(),
                                settings.lease_seconds) for job in jobs]
    # the reply is the protocol's own model (one definition of a claim), serialised once
    reply = protocol.GroupClaim(**dict(claimed[0]), group=claimed[1:])
    return Response(reply.model_dump_json(), media_type="application/json")


def _claim_reply(job: queue.Claimed, run, lease_seconds: float) -> protocol.Claim:
    return protocol.Claim(
        job_id=job.job_id, run_id=job.run_id, attempt=job.attempt, spec=run.spec, map_id=run.map_id,
        map_version=map_version(run.created_at), lease_expires_at=aware(job.lease_expires_at),
        lease_seconds=lease_seconds, lease_token=job.lease_token,
        checkpoint=protocol.CHECKPOINT_FILE if run.checkpoint_sha256 else None,
        checkpoint_sha256=run.checkpoint_sha256,
    )


@router.get(protocol.MAP_ROUTE, response_model=protocol.WorkerMap, summary="Get a claimed job's map",
            responses={**links.WORKER, **links.errors((404, "no such map")), **links.PARAMETERS})
def worker_map(map_id: DbId, session: SessionDep, _: WorkerAccess):
    """A claimed job's map in the JSON map format, with the version the claim named."""
    record = session.get(MapRecord, map_id)
    if record is None:
        raise NotFound("no such map")
    return protocol.WorkerMap(
        map_id=record.id, map_version=map_version(record.created_at), map=queries.maps.map_payload(record)
    )


def map_version(created_at) -> str:
    # maps are immutable; an id reused after a delete comes with a new creation time
    return aware(created_at).isoformat()


@router.post(protocol.HEARTBEAT_ROUTE, response_model=protocol.HeartbeatReply, summary="Renew a lease, report progress",
             responses={**links.WORKER, **links.errors(links.LEASE_LOST, 408),
                        **links.errors((413, "more metric points than BEACON_MAX_HEARTBEAT_POINTS, or a body "
                                             "larger than BEACON_MAX_BODY_BYTES"), 422)})
def heartbeat(job_id: DbId, body: protocol.Heartbeat, lease_token: LeaseToken, session: SessionDep,
              settings: SettingsDep, _: WorkerAccess):
    """Renew the lease, report progress (0..1) and append metric points (one statement). The
    answer's ``cancel_requested`` tells the worker to stop (then fail or release the job)."""
    if len(body.metrics) > settings.max_heartbeat_points:
        raise PayloadTooLarge(f"{len(body.metrics)} metric points in one heartbeat; at most "
                              f"{settings.max_heartbeat_points}: send them over several")
    job = queue.heartbeat(session, job_id=job_id, lease_token=lease_token, progress=body.progress,
                          lease_seconds=settings.lease_seconds)
    metric_points.add(session, run_id=job.run_id, points=[m.model_dump() for m in body.metrics])
    return protocol.HeartbeatReply(cancel_requested=job.cancel_requested, lease_expires_at=aware(job.lease_expires_at))


@router.put(protocol.ARTIFACT_ROUTE, response_model=ArtifactOut, status_code=201,
            summary="Upload a file of a job's run",
            responses={**links.WORKER, **links.errors(
                links.LEASE_LOST, 408,
                (413, "the body is larger than BEACON_MAX_ARTIFACT_BYTES"),
                (422, "a parameter is invalid, the name is not an artifact name (or is traceback.txt), or the "
                      "body does not match X-Checksum-Sha256"),
                503)})
async def upload_artifact(
    job_id: DbId, name: str, request: Request, lease_token: LeaseToken, _: WorkerAccess,
    checksum: Annotated[str, Header(alias=protocol.CHECKSUM_HEADER, description="hex SHA-256 of the body")],
):
    """Store a file of the job's run (the raw body, streamed; its SHA-256 must match
    ``X-Checksum-Sha256`` before it is kept). A file of the same name is replaced;
    ``checkpoint.pt`` is what a later attempt resumes from."""
    app = request.app
    validate_name(name)
    if name == protocol.TRACEBACK_FILE:
        raise ArtifactError(
            NAME_LOC, f"{protocol.TRACEBACK_FILE} is written by the service from a fail call's traceback"
        )
    checksum = validate_checksum(checksum)
    # database work runs in the thread pool: a blocked event loop would stall every request
    run_id = await run_in_threadpool(_held_run_id, app.state.db, job_id, lease_token)
    length = request.headers.get("content-length")
    limit = app.state.settings.max_artifact_bytes
    if length and length.isdigit() and int(length) > limit:
        raise PayloadTooLarge(f"artifact larger than the limit of {limit} bytes")
    sha, size = await app.state.store.save_stream(request.stream(), checksum)
    return await run_in_threadpool(_record_artifact, app.state.db, job_id, lease_token, run_id, name, sha, size)


def _held_run_id(db, job_id: int, lease_token: str) -> int:
    with db.session() as session:
        return queue.held_job(session, job_id, lease_token).run_id


def _record_artifact(db, job_id, lease_token, run_id, name, sha, size) -> ArtifactOut:
    with db.session() as session:
        job = queue.held_job(session, job_id, lease_token)  # still held once the bytes are in
        artifact = queries.artifacts.put(session, run_id=run_id, name=name, sha256=sha, size=size,
                                     content_type=content_type(name), job=job)
        return artifact_out(artifact)


@router.get(protocol.CHECKPOINT_ROUTE, summary="Download the checkpoint to resume from",
            responses={200: {"description": "the checkpoint's bytes; X-Checksum-Sha256 is their digest",
                             "content": {"application/octet-stream": {}}},
                       **links.WORKER, **links.errors((404, "the job's run has no checkpoint"), links.LEASE_LOST),
                       **links.PARAMETERS})
def download_checkpoint(job_id: DbId, lease_token: LeaseToken, session: SessionDep, store: StoreDep,
                        _: WorkerAccess):
    """The checkpoint to resume from; the claim's ``checkpoint_sha256`` is what it hashes to."""
    run_id = queue.held_job(session, job_id, lease_token).run_id
    artifact = queries.artifacts.named(session, run_id=run_id, name=protocol.CHECKPOINT_FILE)
    if artifact is None:
        raise NotFound("no checkpoint for this job")
    return FileResponse(store.path(artifact.sha256), media_type="application/octet-stream",
                        headers={"X-Checksum-Sha256": artifact.sha256})


@router.post(protocol.COMPLETE_ROUTE, status_code=204, summary="Complete a job with its result",
             responses={**links.WORKER, **links.errors(links.LEASE_LOST), **links.BODY,
                        **links.errors((503, "result.json cannot be written to the artifact store"))})
def complete(job_id: DbId, body: protocol.Completion, lease_token: LeaseToken, session: SessionDep, store: StoreDep,
             _: WorkerAccess):
    """Finish the job with its result document (checked against the result.json schema:
    finite, non-negative errors, increasing iterations), store its metrics and history, and
    keep the document as the run's ``result.json`` (it replaces an uploaded one: the result
    travels once, in this body)."""
    try:
        result = validate_result(body.result)
    except ValidationError as exc:
        raise Invalid.of(exc.errors(), ["body", "result"]) from None
    job = queue.complete(session, job_id=job_id, lease_token=lease_token, rmse=result.metrics.get("rmse"))
    run = session.get(Run, job.run_id)
    # attributable: the result is of the spec this run was queued with (raising here rolls
    # the job's transition back with everything else)
    if parse_spec(result.spec).model_dump(mode="json") != parse_spec(run.spec).model_dump(mode="json"):
        raise Invalid.at(["body", "result", "spec"], f"is not the spec of run {run.id}")
    queries.runs.store_result(session, run=run, result=result.model_dump(mode="json"))
    # the finished lease's digest: complete() has cleared it from the job, the token proved it
    queries.artifacts.keep_of_lease(session, run_id=run.id, lease_sha256=queue.token_digest(lease_token))
    sha, size = store.save_bytes(protocol.result_file_bytes(body.result))
    queries.artifacts.put(session, run_id=run.id, name=protocol.RESULT_FILE, sha256=sha, size=size,
                      content_type=content_type(protocol.RESULT_FILE), job=job)
    return Response(status_code=204)


@router.post(protocol.FAIL_ROUTE, status_code=204, summary="Fail a job's attempt",
             responses={**links.WORKER, **links.errors(links.LEASE_LOST), **links.BODY,
                        **links.errors((503, "the traceback cannot be written to the artifact store"))})
def fail(job_id: DbId, body: protocol.Failure, lease_token: LeaseToken, session: SessionDep, store: StoreDep,
         _: WorkerAccess):
    """Give up on this attempt: ``error`` (one line) is public; ``traceback`` is kept as the
    run's ``traceback.txt``, which only admin tokens can read. Retryable failures go back to
    the queue while attempts remain."""
    job = queue.fail(session, job_id=job_id, lease_token=lease_token, error=body.error, retryable=body.retryable)
    if body.traceback:
        sha, size = store.save_bytes(body.traceback.encode())
        queries.artifacts.put(session, run_id=job.run_id, name=protocol.TRACEBACK_FILE, sha256=sha, size=size,
                          content_type=content_type(protocol.TRACEBACK_FILE), job=job)
    return Response(status_code=204)


@router.post(protocol.RELEASE_ROUTE, status_code=204, summary="Hand a job back to the queue",
             responses={**links.WORKER, **links.errors(links.LEASE_LOST), **links.BODY})
def release(job_id: DbId, body: protocol.WorkerBody, lease_token: LeaseToken, session: SessionDep, _: WorkerAccess):
    """Hand the job back to the queue (e.g. on SIGTERM, after uploading a checkpoint); this
    claim does not count against the attempts. A job whose cancel was requested is cancelled."""
    queue.release(session, job_id=job_id, lease_token=lease_token)
    return Response(status_code=204)

