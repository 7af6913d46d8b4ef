"""What the OpenAPI document says about responses. Links: which response field feeds which
later call; they document the flow (submit -> run -> its files; claim -> the job calls) and let
a stateful fuzzer walk it. Errors: the 4xx and 5xx answers a route can give, each with its
body's schema (``errors`` and the presets by scope: ``PUBLIC``, ``READ``, ``SUBMIT``,
``WORKER``, ``BODY``, ``PARAMETERS``), as ``service.auth``, ``service.edge``, the body limit
of ``service.app`` and ``service.errors`` produce them."""

from __future__ import annotations

import copy
from typing import Any

from pydantic import BaseModel, Field


class Problem(BaseModel):
    """An error's body."""

    detail: str = Field(description="what went wrong")


class ErrorEntry(BaseModel):
    loc: list[str | int] = Field(description='the field\'s path, e.g. ["body", "spec", "training", "lr"]')
    msg: str
    type: str
    input: Any = Field(None, description="the refused value (scalars only, long text cut)")
    ctx: dict[str, Any] | None = None


class ValidationProblem(BaseModel):
    """A 422's body: what was refused, one entry per field; a plain message for a value that
    passed validation but no database column can hold."""

    detail: list[ErrorEntry] | str


_BEARER = {"WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}}
_CLOSE = {"Connection": {"description": "close: the rest of the body is not read", "schema": {"type": "string"}}}
ERRORS: dict[int, dict] = {
    401: {"model": Problem, "headers": _BEARER,
          "description": "no valid token: none sent, or an Authorization header that is not "
                         "'Bearer <token>' with a known token"},
    403: {"model": Problem, "description": "the token lacks the scope this route needs"},
    404: {"model": Problem, "description": "not found"},
    408: {"model": Problem, "headers": _CLOSE,
          "description": "the request body stalled (nothing for BEACON_BODY_IDLE_SECONDS) or did not "
                         "arrive whole within BEACON_BODY_DEADLINE_SECONDS"},
    409: {"model": Problem, "description": "the request conflicts with what is stored"},
    413: {"model": Problem,
          "content": {"text/plain": {"schema": {"type": "string", "example": "Content Too Large"}}},
          "description": "the body is larger than BEACON_MAX_BODY_BYTES (answered as text/plain "
                         "'Content Too Large' before the route runs)"},
    422: {"model": ValidationProblem,
          "description": "a parameter or the body is invalid (a NUL byte in the path or query included)"},
    503: {"model": Problem, "description": "the artifact store cannot be written (not the client's fault)"},
}


def errors(*statuses: int | tuple[int, str]) -> dict:
    """Error responses for a route's ``responses=``: each status with its shared description and
    body schema, or ``(status, description)`` for what it means on this route."""
    out = {}
    for entry in statuses:
        status, description = entry if isinstance(entry, tuple) else (entry, None)
        # a deep copy: FastAPI writes into the nested dicts of what it is given
        out[status] = {**copy.deepcopy(ERRORS[status]), **({"description": description} if description else {})}
    return out


# by the scope a route needs (service.auth): any request with an invalid token is a 401, even
# on a public route; a caller without a token is a 401 wherever a scope is needed (for reads,
# unless BEACON_ANONYMOUS_READ is on); a token without the scope is a 403
PUBLIC = errors((401, "an Authorization header was sent that is not a valid token (this route needs none)"))
READ = errors((401, "no valid token, and anonymous reads are off (or the Authorization header is invalid)"),
              (403, "a worker token: reads need a submit or admin token"))
SUBMIT = errors(401, (403, "the token lacks the submit scope (a worker token)"))
WORKER = errors(401, (403, "the token lacks the worker scope (a submit token)"))
ADMIN = errors(401, (403, "the token lacks the admin scope"))
# what any route with parameters, or with a body, can answer besides its own errors
PARAMETERS = errors(422)
BODY = errors(408, 413, 422)
LEASE_LOST = (409, "the lease token does not hold this job (expired, reassigned, finished, or never this "
                   "caller's; a job id that does not exist is answered the same)")


def _link(operation: str, **parameters: str) -> dict:
    return {"operationId": operation, "parameters": parameters}


def responses(status: int, description: str, **links: dict) -> dict:
    return {status: {"description": description, "links": links}}


EXPERIMENT = responses(
    201, "created (committed before this answer)",
    GetExperiment=_link("get_experiment", experiment_id="$response.body#/id"),
    CancelExperiment=_link("cancel_experiment", experiment_id="$response.body#/id"),
    ListItsRuns=_link("list_runs", experiment_id="$response.body#/id"),
    GetFirstRun=_link("get_run", run_id="$response.body#/runs/0/id"),
    CancelFirstRun=_link("cancel_run", run_id="$response.body#/runs/0/id"),
    RetryFirstRun=_link("retry_run", run_id="$response.body#/runs/0/id"),
    ClaimAJob=_link("claim"),  # what a worker does next
)
MAP = responses(
    201, "created",
    GetMap=_link("get_map", ref="$response.body#/name"),
    DeleteMap=_link("delete_map", ref="$response.body#/name"),
    ListRunsOnIt=_link("list_runs", map="$response.body#/name"),
)
DATASET = responses(
    201, "created (committed before this answer)",
    GetDataset=_link("get_dataset", ref="$response.body#/name"),
    DownloadPoints=_link("download_dataset_file", ref="$response.body#/name", name="points"),
    DownloadTransmitters=_link("download_dataset_file", ref="$response.body#/name", name="transmitters"),
    DeleteDataset=_link("delete_dataset", ref="$response.body#/name"),
)
RUN = responses(
    200, "the run",
    GetPlacement=_link("get_placement", run_id="$response.body#/id"),
    GetErrorMap=_link("get_error_map", run_id="$response.body#/id"),
    GetHistory=_link("get_history", run_id="$response.body#/id"),
    ListArtifacts=_link("list_artifacts", run_id="$response.body#/id"),
)
_HELD = {"job_id": "$response.body#/job_id", "header.X-Lease-Token": "$response.body#/lease_token"}
CLAIM = responses(
    200, "a job, leased to the caller",
    Heartbeat=_link("heartbeat", **_HELD),
    Complete=_link("complete", **_HELD),
    Fail=_link("fail", **_HELD),
    Release=_link("release", **_HELD),
    UploadArtifact=_link("upload_artifact", **_HELD),
    DownloadCheckpoint=_link("download_checkpoint", **_HELD),
    GetItsMap=_link("worker_map", map_id="$response.body#/map_id"),
    GetItsRun=_link("get_run", run_id="$response.body#/run_id"),
)
