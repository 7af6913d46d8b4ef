"""Finding 8 of the uploads review, its header part, against the real ``beacon-service
serve`` process: uvicorn never closed a connection whose request head never finished (or
that sent nothing at all)."""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from tests.service.helpers import running_service

TIMEOUT = 1.0  # BEACON_HEADER_TIMEOUT_SECONDS in these tests


def closed_within(url: str, send: bytes, limit: float) -> float | None:
    """Seconds until the server closes a connection that sent ``send`` and nothing more
    (None: still open after ``limit``)."""
    host, port = url.removeprefix("http://").split(":")
    start = time.monotonic()
    with socket.create_connection((host, int(port)), timeout=limit) as conn:
        if send:
            conn.sendall(send)
        try:
            while conn.recv(4096):
                pass  # a 4xx the server may write before closing
        except TimeoutError:
            return None
    return time.monotonic() - start


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    path = tmp_path_factory.mktemp("serving")
    with running_service(f"sqlite:///{path / 'beacon.db'}", path / "artifacts",
                         BEACON_HEADER_TIMEOUT_SECONDS=TIMEOUT) as (url, _proc):
        yield url


@pytest.mark.parametrize("send", [b"", b"GET /healthz HTTP/1.1\r\nHost: x\r\n", b"GET /heal"])
def test_a_connection_whose_head_never_finishes_is_closed(service, send):
    seconds = closed_within(service, send, limit=15 * TIMEOUT)
    assert seconds is not None, "the connection was still open"
    assert seconds >= 0.5 * TIMEOUT


def test_a_slow_but_whole_head_and_keep_alive_requests_are_served(service):
    host, port = service.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as conn:
        for _ in range(2):  # two requests on one connection, each head sent in pieces
            for piece in (b"GET /healthz HTTP/1.1\r\n", b"Host: x\r\n", b"\r\n"):
                conn.sendall(piece)
                time.sleep(0.2 * TIMEOUT)
            reply = conn.recv(4096)
            assert reply.startswith(b"HTTP/1.1 200"), reply
    assert httpx.get(service + "/healthz", timeout=10).status_code == 200
