"""Findings 3 and 8: bodies are bounded on the bytes actually read, authentication comes
before the body, and a stalled body is cut. Real service processes over real sockets."""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from tests.security.helpers import claim, held, submit
from tests.service.helpers import SUBMIT, running_service


def rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def chunks(total: int, size: int = 1 << 20):
    block = b" " * size
    for _ in range(total // size):
        yield block


def post_chunked(url: str, total: int, headers: dict) -> int | None:
    """POST ``total`` bytes chunked (no Content-Length); the status, or None if the server
    hung up before answering (it may refuse without reading the rest)."""
    try:
        res = httpx.post(url + "/api/v1/experiments", content=chunks(total), timeout=60,
                         headers={**headers, "Content-Type": "application/json"})
        return res.status_code
    except httpx.HTTPError:
        return None


@pytest.fixture
def service(tmp_path):
    with running_service(f"sqlite:///{tmp_path / 'svc.db'}", tmp_path / "art", BEACON_BODY_IDLE_SECONDS=1,
                         BEACON_BODY_DEADLINE_SECONDS=5) as (url, proc):
        yield url, proc


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_an_unauthenticated_300mb_chunked_body_is_refused_unread(service):
    url, proc = service
    httpx.get(url + "/healthz")
    before = rss_kib(proc.pid)
    status = post_chunked(url, 300 << 20, {})
    after = rss_kib(proc.pid)
    assert status in (401, None)
    assert (after - before) < 20 * 1024, f"RSS grew {(after - before) / 1024:.1f} MB"
    # and the refusal is a 401 the client can read when it sends a little
    assert httpx.post(url + "/api/v1/experiments", content=b"{}").status_code == 401


@pytest.mark.slow  # starts a process (docs/testing.md)
@pytest.mark.parametrize("mb", [20, 200])
def test_an_oversized_chunked_body_with_a_token_is_a_413(service, mb):
    url, proc = service
    status = post_chunked(url, mb << 20, SUBMIT)
    assert status in (413, None)
    if status is None:  # the server answered 413 and closed mid-upload: ask again with a small overflow
        assert post_chunked(url, 11 << 20, SUBMIT) in (413, None)
    assert proc.poll() is None
    assert httpx.get(url + "/api/v1/runs", headers=SUBMIT).json()["total"] == 0


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_a_stalled_body_is_cut_with_a_408(service):
    url, proc = service
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=30) as sock:
        sock.sendall(b"POST /api/v1/experiments HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer sub-token\r\n"
                     b"Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"spec\":")
        started = time.monotonic()
        answer = sock.recv(4096)  # waits for the server's verdict on the stalled body
        waited = time.monotonic() - started
    assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
    assert waited < 25
    # a slow drip is cut by the whole-body deadline even though each byte beats the idle limit
    with socket.create_connection((host, int(port)), timeout=30) as sock:
        sock.sendall(b"POST /api/v1/experiments HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer sub-token\r\n"
                     b"Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n")
        sock.settimeout(0.5)
        answer = b""
        for _ in range(100):
            try:
                sock.sendall(b" ")
                answer = sock.recv(4096)
                if answer:
                    break
            except TimeoutError:
                continue
            except OSError:
                break
    assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
    assert httpx.get(url + "/healthz").status_code == 200


def test_a_heartbeat_is_capped_at_max_heartbeat_points(client):
    submit(client)
    job = claim(client)
    points = [{"name": "mse", "iteration": i, "value": 1.0} for i in range(10_001)]
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job),
                      json={"metrics": points})
    assert res.status_code == 413
    ok = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job),
                     json={"metrics": points[:10_000]})
    assert ok.status_code == 200
    hist = client.get(f"/api/v1/runs/{job['run_id']}/history?name=mse&max_points=100000", headers=SUBMIT).json()
    assert hist["mse"]["iteration"] == list(range(10_000))
