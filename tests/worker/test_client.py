"""The service client against a real local HTTP server."""

from __future__ import annotations

import hashlib
import os

import pytest
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from beaconlib import protocol
from tests.worker.fake_service import serving
from worker.client import Lease, ServiceClient, Unreachable, bounded, one_line


def flaky_upload_app(failures: int):
    """PUT artifacts: reads the whole body, answers 500 the first ``failures`` times."""
    attempts: list[dict] = []

    async def put(request: Request) -> Response:
        body = await request.body()
        attempts.append({"body": body, "headers": dict(request.headers)})
        if len(attempts) <= failures:
            return JSONResponse({"detail": "try again"}, 500)
        return JSONResponse({"name": request.path_params["name"], "size": len(body),
                             "sha256": hashlib.sha256(body).hexdigest()}, 201)

    return Starlette(
        routes=[Route("/api/v1/worker/jobs/{job_id:int}/artifacts/{name}", put, methods=["PUT"])]
    ), attempts


@pytest.fixture
def payload(tmp_path):
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(os.urandom(3 * (1 << 20) + 12345))  # several 1 MiB chunks and a tail
    return path


def test_an_upload_answered_500_is_sent_again_whole(payload):
    app, attempts = flaky_upload_app(failures=2)
    lease = Lease(job_id=7, token="tok-123", worker_id="w-1")
    with serving(app) as url:
        client = ServiceClient(url, "wrk-token", retry_seconds=30)
        try:
            answer = client.upload(lease, "checkpoint.pt", payload)
        finally:
            client.close()
    data = payload.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    assert len(attempts) == 3  # two 500s, then accepted
    for attempt in attempts:  # every attempt carried the whole file and the headers
        assert attempt["body"] == data
        assert attempt["headers"]["x-checksum-sha256"] == digest
        assert attempt["headers"]["x-lease-token"] == "tok-123"
        assert attempt["headers"]["content-length"] == str(len(data))
    assert answer == {"name": "checkpoint.pt", "size": len(data), "sha256": digest}


def test_an_upload_that_keeps_failing_gives_up_with_unreachable(payload):
    app, attempts = flaky_upload_app(failures=10**6)
    with serving(app) as url:
        client = ServiceClient(url, None, retry_seconds=1)
        try:
            with pytest.raises(Unreachable, match="HTTP 500"):
                client.upload(Lease(1, "t", "w"), "result.json", payload)
        finally:
            client.close()
    assert len(attempts) >= 2 and all(a["body"] == payload.read_bytes() for a in attempts)


def test_errors_go_as_one_bounded_line():
    assert one_line("ValueError: bad\n  at line 3\r\n") == "ValueError: bad at line 3"
    assert len(one_line("x" * 5000)) == 1000 and one_line("x" * 5000).endswith("...")
    assert one_line("") and "\n" not in one_line("\n\n")


def test_a_long_traceback_keeps_its_frames_and_its_exception():
    tb = "Traceback (most recent call last):\n" + "x" * 300_000 + "\nValueError: the end"
    cut = bounded(tb)
    assert len(cut) <= protocol.MAX_TRACEBACK_CHARS
    assert cut.startswith("Traceback (most recent call last):") and cut.endswith("ValueError: the end")
    assert "characters cut" in cut and bounded("short") == "short"
