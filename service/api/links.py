"""OpenAPI links: which response field feeds which later call. They document the flow
(submit -> run -> its files; claim -> the job calls) and let a stateful fuzzer walk it."""

from __future__ import annotations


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
)
