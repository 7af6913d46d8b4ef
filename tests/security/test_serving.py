"""Finding 8 of the uploads review, its serving part, against the real ``beacon-service
serve`` process: uvicorn never closed a connection whose request head never finished (or
that sent nothing at all), and ``serve --workers 2`` failed to come up under load."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import httpx
import pytest

from tests.service.helpers import (
    free_port,
    running_service,
    service_env,
    stop_processes,
    wait_healthy,
)

pytestmark = pytest.mark.slow  # a real service process per test (docs/testing.md)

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


def test_serve_with_two_workers_comes_up_under_load(tmp_path):
    """A busy process per core while ``serve --workers 2`` starts: both server processes come
    up (each logs ``service.started``) and none is killed and started again by uvicorn's
    supervisor, whose health check they now have BEACON_WORKER_START_SECONDS to answer."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 1)]
    port, log = free_port(), tmp_path / "serve.log"
    env = service_env(f"sqlite:///{tmp_path / 'beacon.db'}", tmp_path / "artifacts", BEACON_PORT=port)
    with open(log, "wb") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--workers", "2"], env=env,
                                stdout=subprocess.DEVNULL, stderr=stderr)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", proc, timeout=240)
        deadline = time.monotonic() + 240
        while len(started(log)) < 2:  # the other process may still be starting
            assert time.monotonic() < deadline and proc.poll() is None, log.read_text()[-2000:]
            time.sleep(0.2)
        for burner in burners:
            burner.kill()
        assert {httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=10).status_code for _ in range(20)} == {200}
        assert len(started(log)) == 2, log.read_text()[-2000:]  # two processes, no restarts
    finally:
        for burner in burners:
            burner.kill()
        stop_processes(proc, grace=30)


def started(log) -> set[str]:
    """The pids of the server processes that logged ``service.started``."""
    return {part.removeprefix("pid=") for line in log.read_text().splitlines() if "service.started" in line
            for part in line.split() if part.startswith("pid=")}
