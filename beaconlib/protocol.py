"""The worker protocol, typed once for both ends: the service's worker API
(``service.api.worker``) validates what it receives with these models, and the worker's
client (``worker.client``) builds its bodies and reads the service's answers with them.

    POST /api/v1/worker/claim                 ClaimRequest -> GroupClaim (or 204)
    GET  /api/v1/worker/maps/{map_id}         -> WorkerMap
    POST /api/v1/worker/jobs/{id}/heartbeat   Heartbeat -> HeartbeatReply
    PUT  /api/v1/worker/jobs/{id}/artifacts/{name}   the file's bytes (X-Checksum-Sha256)
    GET  /api/v1/worker/jobs/{id}/checkpoint  the checkpoint's bytes
    POST /api/v1/worker/jobs/{id}/complete    Completion (its ``result`` is the result document)
    POST /api/v1/worker/jobs/{id}/fail        Failure
    POST /api/v1/worker/jobs/{id}/release     WorkerBody
    GET  /api/v1/worker/jobs/{id}/datasets/{dataset_id}/files/{name}   a survey job's dataset file

The routes are declared once, below (``*_ROUTE``, relative to ``WORKER_BASE``).

Every job-scoped call carries the claim's ``lease_token`` as ``X-Lease-Token``. The result
travels once: the completion's ``result`` is the run's ``result.json`` (the service checks
it against ``beaconlib.results`` and writes the artifact from it, byte for byte what
``result_file_bytes`` gives the worker's own copy); its ``history`` is the run's record of
metric points, so the points a heartbeat sends are live progress only.

What a worker sends is refused when it is not exactly what the service takes (unknown
fields, NaN, a coerced ``"yes"``); what the service answers is read leniently (a newer
service may add fields). Pure pydantic, no torch."""

from __future__ import annotations

import json
from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

# the worker API's routes, declared once: the service's router mounts them (relative to
# WORKER_BASE), the worker's client calls ``worker_path`` of them
API_BASE = "/api/v1"
WORKER_BASE = f"{API_BASE}/worker"
CLAIM_ROUTE = "/claim"
MAP_ROUTE = "/maps/{map_id}"
HEARTBEAT_ROUTE = "/jobs/{job_id}/heartbeat"
ARTIFACT_ROUTE = "/jobs/{job_id}/artifacts/{name}"
CHECKPOINT_ROUTE = "/jobs/{job_id}/checkpoint"
COMPLETE_ROUTE = "/jobs/{job_id}/complete"
FAIL_ROUTE = "/jobs/{job_id}/fail"
RELEASE_ROUTE = "/jobs/{job_id}/release"
DATASET_FILE_ROUTE = "/jobs/{job_id}/datasets/{dataset_id}/files/{name}"  # a survey job's dataset


def worker_path(route: str, **params) -> str:
    """The full path of one of the worker routes with its parameters filled in (ids as
    integers: ``worker_path(HEARTBEAT_ROUTE, job_id=3)``)."""
    return WORKER_BASE + route.format(**{k: int(v) if k.endswith("_id") else v for k, v in params.items()})

# the files of a run, by name
RESULT_FILE = "result.json"  # the result document (written by the service from the completion)
RECORDING_FILE = "recording.rrd"  # the Rerun recording
CHECKPOINT_FILE = "checkpoint.pt"  # what a later attempt resumes from (private)
TRACEBACK_FILE = "traceback.txt"  # written by the service from a fail's traceback (private)
PLACEMENTS_FILE = "placements.json"  # a learned placement's snapshots, for the run page
INSTALL_SHEET_FILE = "install_sheet.csv"  # a local run's placement as the list to mount (the service serves it)

LEASE_HEADER = "X-Lease-Token"
WORKER_HEADER = "X-Worker-Id"
CHECKSUM_HEADER = "X-Checksum-Sha256"

MAX_ERROR_CHARS = 1000
MAX_TRACEBACK_CHARS = 100_000
MAX_GROUP_CLAIM = 64


class _Sent(BaseModel):
    # no NaN or Infinity, not even as the strings "NaN" or "1e400" (lax floats take those)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


WorkerId = Annotated[str, Field(min_length=1, max_length=200, description="a label shown on runs; not a proof")]
OneLine = Annotated[str, Field(min_length=1, max_length=MAX_ERROR_CHARS, pattern=r"^[^\r\n]*$")]


class ClaimRequest(_Sent):
    worker_id: WorkerId
    capabilities: Annotated[list[Annotated[str, Field(max_length=40)]], Field(max_length=20)] = []
    max_jobs: Annotated[int, Field(strict=True, ge=1, le=MAX_GROUP_CLAIM, description=(
        "up to this many jobs of one sweep that can train as one model (the first job's group "
        "key); the others come in ``group``, each with its own lease"))] = 1


class Claim(BaseModel):
    """One claimed job: what to run and the lease that proves this worker holds it."""

    job_id: int
    run_id: int
    attempt: int
    spec: dict[str, Any]
    map_id: int
    map_version: str  # with map_id, the cache key of the map (GET /api/v1/worker/maps/{map_id})
    lease_expires_at: datetime
    lease_seconds: float
    # the lease's proof, new for each attempt: send it as X-Lease-Token on every call for this job
    lease_token: str
    checkpoint: str | None  # artifact name to resume from
    checkpoint_sha256: str | None  # what the downloaded checkpoint must hash to


class GroupClaim(Claim):
    """The first claimed job, and the other members of its group (``max_jobs`` > 1), each a
    whole claim of its own: its own lease, token and checkpoint."""

    group: list[Claim] = []

    def claims(self) -> list[Claim]:
        """Every claimed job, the first one first (each without a group of its own)."""
        return [Claim.model_validate(self.model_dump(exclude={"group"})), *self.group]


class WorkerMap(BaseModel):
    map_id: int
    map_version: str
    map: dict[str, Any]


class MetricPoint(_Sent):
    # strict: a number stays a number ("3.5", true or 3.0 as an iteration are refused, not coerced)
    name: Annotated[str, Field(min_length=1, max_length=100)]
    iteration: Annotated[int, Field(strict=True, ge=0, le=2**63 - 1)]  # a BIGINT on both databases
    value: Annotated[float, Field(strict=True)]


class Heartbeat(_Sent):
    worker_id: WorkerId | None = None
    progress: Annotated[float, Field(strict=True, ge=0, le=1)] | None = None
    # capped by the service's max_heartbeat_points (413 above)
    metrics: list[MetricPoint] = []


class HeartbeatReply(BaseModel):
    cancel_requested: bool
    lease_expires_at: datetime


class Completion(_Sent):
    worker_id: WorkerId | None = None
    result: dict[str, Any]  # the result document, checked against beaconlib.results (ResultDocument)


class Failure(_Sent):
    worker_id: WorkerId | None = None
    error: OneLine  # shown to every reader of the run
    # strict: ``true`` or ``false`` only ("yes", 1 or "false" would be coerced by lax pydantic)
    retryable: Annotated[bool, Field(strict=True)] = True
    # kept as the run's ``traceback.txt``, an artifact only admin tokens can read
    traceback: Annotated[str, Field(max_length=MAX_TRACEBACK_CHARS)] | None = None


class WorkerBody(_Sent):
    """A job-scoped call with nothing to say but who calls (release)."""

    worker_id: WorkerId | None = None


def result_file_bytes(doc: dict) -> bytes:
    """``result.json``'s bytes for a result document: the worker's local copy and the
    artifact the service writes from a completion are the same file."""
    return json.dumps(doc, indent=1).encode()
