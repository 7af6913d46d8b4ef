"""The worker protocol's models (beaconlib.protocol): what one end writes the other reads
back unchanged, and what the service must refuse is refused naming the field."""

from __future__ import annotations

import json
import math

import pytest
from pydantic import ValidationError

from beaconlib.protocol import (
    Claim,
    ClaimRequest,
    Completion,
    Failure,
    GroupClaim,
    Heartbeat,
    HeartbeatReply,
    MetricPoint,
    WorkerBody,
    result_file_bytes,
)

CLAIM = {"job_id": 3, "run_id": 5, "attempt": 1, "spec": {"name": "a", "preset": "smoke"}, "map_id": 1,
         "map_version": "2024-01-01T00:00:00+00:00", "lease_expires_at": "2099-01-01T00:00:00+00:00",
         "lease_seconds": 30.0, "lease_token": "tok", "checkpoint": None, "checkpoint_sha256": None}


@pytest.mark.parametrize("body", [
    ClaimRequest(worker_id="w1", capabilities=["cuda"], max_jobs=4),
    Heartbeat(worker_id="w1", progress=0.5, metrics=[MetricPoint(name="mse", iteration=10, value=0.25)]),
    Heartbeat(),
    Completion(worker_id="w1", result={"metrics": {"rmse": 0.1}, "history": {"iteration": [1, 2]}}),
    Failure(worker_id="w1", error="boom", retryable=False, traceback="Traceback ...\nValueError: boom"),
    Failure(error="boom"),
    WorkerBody(worker_id="w1"),
], ids=lambda b: type(b).__name__)
def test_a_body_round_trips_through_its_json(body):
    again = type(body).model_validate(json.loads(json.dumps(body.model_dump(mode="json"))))
    assert again == body


def test_a_group_claim_is_each_of_its_claims_with_its_own_lease():
    second = {**CLAIM, "job_id": 4, "run_id": 6, "lease_token": "tok-2", "checkpoint": "checkpoint.pt",
              "checkpoint_sha256": "ab" * 32}
    group = GroupClaim.model_validate({**CLAIM, "group": [second]})
    claims = group.claims()
    assert [type(c) for c in claims] == [Claim, Claim]
    assert [(c.job_id, c.lease_token, c.checkpoint) for c in claims] == [
        (3, "tok", None),
        (4, "tok-2", "checkpoint.pt"),
    ]
    assert claims[0] == Claim.model_validate(CLAIM)
    # one job alone (and an older service's answer, which has no group)
    assert [c.job_id for c in GroupClaim.model_validate(CLAIM).claims()] == [3]
    # what the service answers is read leniently: a newer service may add fields
    assert GroupClaim.model_validate({**CLAIM, "priority": 7}).claims()[0].job_id == 3


def test_a_reply_is_typed():
    reply = HeartbeatReply.model_validate({"cancel_requested": True, "lease_expires_at": "2099-01-01T00:00:00+00:00"})
    assert reply.cancel_requested is True and reply.lease_expires_at.year == 2099


@pytest.mark.parametrize("model,data,loc", [
    (Failure, {"error": "e", "retryable": "yes"}, ("retryable",)),
    (Failure, {"error": "e", "retryable": 1}, ("retryable",)),
    (Failure, {"error": "e", "retryable": None}, ("retryable",)),
    (Failure, {"error": "two\nlines"}, ("error",)),
    (Failure, {"error": ""}, ("error",)),
    (Failure, {"error": "e", "traceback": "x" * 100_001}, ("traceback",)),
    (Heartbeat, {"progress": math.nan}, ("progress",)),
    (Heartbeat, {"progress": 1.5}, ("progress",)),
    (Heartbeat, {"progress": True}, ("progress",)),
    (Heartbeat, {"metrics": [{"name": "mse", "iteration": 3.0, "value": 1.0}]}, ("metrics", 0, "iteration")),
    (Heartbeat, {"metrics": [{"name": "mse", "iteration": 3, "value": "1.0"}]}, ("metrics", 0, "value")),
    (MetricPoint, {"name": "mse", "iteration": 3, "value": math.inf}, ("value",)),
    (ClaimRequest, {"worker_id": "w", "max_jobs": 65}, ("max_jobs",)),
    (ClaimRequest, {"worker_id": "w", "max_jobs": "2"}, ("max_jobs",)),
    (ClaimRequest, {"worker_id": ""}, ("worker_id",)),
    (ClaimRequest, {"worker_id": "w", "lease": "x"}, ("lease",)),
    (Completion, {"worker_id": "w"}, ("result",)),
    (WorkerBody, {"worker_id": "w", "extra": 1}, ("extra",)),
])
def test_a_refusal_names_the_field(model, data, loc):
    with pytest.raises(ValidationError) as caught:
        model.model_validate(data)
    assert [e["loc"] for e in caught.value.errors()] == [loc]


def test_the_result_file_is_the_documents_json():
    doc = {"metrics": {"rmse": 0.1, "name": "ü"}, "history": {"iteration": [1]}}
    data = result_file_bytes(doc)
    assert json.loads(data) == doc and data == json.dumps(doc, indent=1).encode()
    # what the service reads from a completion's JSON gives the worker's file back byte for byte
    assert result_file_bytes(json.loads(json.dumps({"result": doc}))["result"]) == data
