"""A small real HTTP server speaking the worker side of the service protocol, for tests of
the worker against faults the real service cannot be made to produce on demand.

It checks what the service checks about a worker's calls — the claim's lease token on
every job-scoped call (409 otherwise), the upload checksum, progress in [0, 1], a one-line
error and a bounded traceback (422 otherwise) — and records every call. ``faults`` makes a
named call answer a fixed status. It runs under uvicorn in a thread of the test process on
a socket bound before the server starts (connections queue until it accepts)."""

from __future__ import annotations

import hashlib
import secrets
import socket
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field

import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from beaconlib import protocol
from beaconlib.sim.maps import load_map

MAP_VERSION = "2024-01-01T00:00:00+00:00"


@dataclass
class FakeJob:
    job_id: int
    spec: dict
    checkpoint: bytes | None = None
    checkpoint_sha256: str | None = None  # default: the checkpoint's true digest
    cancel_requested: bool = False
    faults: dict[str, int] = field(default_factory=dict)  # "upload:recording.rrd", "complete", ... -> status
    token: str | None = None
    state: str = "queued"
    artifacts: dict[str, bytes] = field(default_factory=dict)
    heartbeats: list[dict] = field(default_factory=list)  # {"progress", "points", "status"}
    metrics: list[dict] = field(default_factory=list)
    result: dict | None = None
    failure: dict | None = None
    ended: threading.Event = field(default_factory=threading.Event)  # complete, fail or release
    beating: threading.Event = field(default_factory=threading.Event)  # a first heartbeat came

    def history(self, name: str) -> list[int]:
        return [m["iteration"] for m in self.metrics if m["name"] == name]


class FakeService:
    def __init__(self):
        self.lock = threading.Lock()
        self.jobs: dict[int, FakeJob] = {}
        self.queue: list[int] = []
        self.calls: list[tuple[str, int | None, int]] = []  # (what, job id, status)
        self.map = load_map("map1").to_dict()
        self.app = Starlette(routes=[
            Route("/api/v1/worker/claim", self.claim, methods=["POST"]),
            Route("/api/v1/worker/maps/{map_id:int}", self.get_map, methods=["GET"]),
            Route("/api/v1/worker/jobs/{job_id:int}/heartbeat", self.heartbeat, methods=["POST"]),
            Route("/api/v1/worker/jobs/{job_id:int}/artifacts/{name}", self.upload, methods=["PUT"]),
            Route("/api/v1/worker/jobs/{job_id:int}/checkpoint", self.checkpoint, methods=["GET"]),
            Route("/api/v1/worker/jobs/{job_id:int}/complete", self.complete, methods=["POST"]),
            Route("/api/v1/worker/jobs/{job_id:int}/fail", self.fail, methods=["POST"]),
            Route("/api/v1/worker/jobs/{job_id:int}/release", self.release, methods=["POST"]),
        ])

    def add_job(self, spec: dict, **kwargs) -> FakeJob:
        with self.lock:
            job = FakeJob(job_id=len(self.jobs) + 1, spec=spec, **kwargs)
            if job.checkpoint is not None and job.checkpoint_sha256 is None:
                job.checkpoint_sha256 = hashlib.sha256(job.checkpoint).hexdigest()
            self.jobs[job.job_id] = job
            self.queue.append(job.job_id)
            return job

    def statuses(self, what: str) -> list[int]:
        return [status for name, _, status in self.calls if name == what]

    # -- helpers ------------------------------------------------------------------------------
    def _answer(self, what: str, job_id: int | None, response: Response) -> Response:
        with self.lock:
            self.calls.append((what, job_id, response.status_code))
        return response

    def _held(self, request: Request, what: str) -> tuple[FakeJob | None, Response | None]:
        job = self.jobs.get(request.path_params["job_id"])
        if job is None:
            return None, self._answer(what, None, JSONResponse({"detail": "no such job"}, 404))
        if job.state != "running" or request.headers.get("x-lease-token") != job.token or not job.token:
            return None, self._answer(what, job.job_id, JSONResponse({"detail": "lease not held"}, 409))
        if what in job.faults:
            return None, self._answer(what, job.job_id, JSONResponse({"detail": "injected fault"}, job.faults[what]))
        return job, None

    @staticmethod
    def _invalid(msg: str) -> JSONResponse:
        return JSONResponse({"detail": [{"loc": ["body"], "msg": msg, "type": "value_error"}]}, 422)

    # -- routes -------------------------------------------------------------------------------
    async def claim(self, request: Request) -> Response:
        body = await request.json()
        with self.lock:
            job = self.jobs[self.queue.pop(0)] if self.queue else None
            if job is not None:
                job.state, job.token = "running", secrets.token_urlsafe(24)
        if job is None:
            return self._answer("claim", None, Response(status_code=204))
        assert body["worker_id"]
        return self._answer("claim", job.job_id, JSONResponse({
            "job_id": job.job_id, "run_id": job.job_id, "attempt": 1, "spec": job.spec, "map_id": 1,
            "map_version": MAP_VERSION, "lease_expires_at": "2099-01-01T00:00:00+00:00", "lease_seconds": 30.0,
            "lease_token": job.token, "checkpoint": "checkpoint.pt" if job.checkpoint is not None else None,
            "checkpoint_sha256": job.checkpoint_sha256,
        }))

    async def get_map(self, request: Request) -> Response:
        return self._answer("map", None, JSONResponse({"map_id": 1, "map_version": MAP_VERSION, "map": self.map}))

    async def heartbeat(self, request: Request) -> Response:
        job, refused = self._held(request, "heartbeat")
        if refused is not None:
            return refused
        body = await request.json()
        progress = body.get("progress")
        ok = progress is None or 0.0 <= progress <= 1.0
        job.heartbeats.append(
            {"progress": progress, "points": len(body.get("metrics", [])), "status": 200 if ok else 422}
        )
        job.beating.set()
        if not ok:
            return self._answer("heartbeat", job.job_id, self._invalid(f"progress {progress} is not in [0, 1]"))
        job.metrics.extend(body.get("metrics", []))
        return self._answer("heartbeat", job.job_id, JSONResponse({
            "cancel_requested": job.cancel_requested, "lease_expires_at": "2099-01-01T00:00:00+00:00"}))

    async def upload(self, request: Request) -> Response:
        name = request.path_params["name"]
        job, refused = self._held(request, f"upload:{name}")
        if refused is not None:
            await request.body()
            return refused
        data = await request.body()
        checksum = request.headers.get("x-checksum-sha256")
        if checksum != hashlib.sha256(data).hexdigest():
            return self._answer(f"upload:{name}", job.job_id, self._invalid("checksum missing or wrong"))
        job.artifacts[name] = data
        return self._answer(f"upload:{name}", job.job_id, JSONResponse(
            {"name": name, "size": len(data), "sha256": checksum}, 201))

    async def checkpoint(self, request: Request) -> Response:
        job, refused = self._held(request, "checkpoint")
        if refused is not None:
            return refused
        if job.checkpoint is None:
            return self._answer("checkpoint", job.job_id, JSONResponse({"detail": "no checkpoint"}, 404))
        return self._answer("checkpoint", job.job_id, Response(job.checkpoint, media_type="application/octet-stream"))

    async def complete(self, request: Request) -> Response:
        job, refused = self._held(request, "complete")
        if refused is not None:
            return refused
        job.result = protocol.Completion.model_validate(await request.json()).result
        job.artifacts[protocol.RESULT_FILE] = protocol.result_file_bytes(job.result)  # as the service keeps it
        job.state = "succeeded"
        job.ended.set()
        return self._answer("complete", job.job_id, Response(status_code=204))

    async def fail(self, request: Request) -> Response:
        job, refused = self._held(request, "fail")
        if refused is not None:
            return refused
        body = await request.json()
        error, tb = body.get("error"), body.get("traceback")
        if not isinstance(error, str) or not 1 <= len(error) <= 1000 or "\n" in error or "\r" in error:
            return self._answer("fail", job.job_id, self._invalid("error must be one line of 1..1000 characters"))
        if tb is not None and (not isinstance(tb, str) or len(tb) > 100_000):
            return self._answer("fail", job.job_id, self._invalid("traceback longer than 100000 characters"))
        job.failure = body
        job.state = "failed"
        job.ended.set()
        return self._answer("fail", job.job_id, Response(status_code=204))

    async def release(self, request: Request) -> Response:
        job, refused = self._held(request, "release")
        if refused is not None:
            return refused
        job.state = "released"
        job.ended.set()
        return self._answer("release", job.job_id, Response(status_code=204))


@contextmanager
def serving(app):
    """Serve ``app`` on a free local port for the block; yields the base URL."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(64)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(15)
        sock.close()
