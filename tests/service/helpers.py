"""Start the real service as a uvicorn subprocess for process-level tests."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager

import httpx

TOKENS = {"sub-token": ["submit"], "wrk-token": ["worker"], "wrk2-token": ["worker"], "adm-token": ["admin"]}
SUBMIT = {"Authorization": "Bearer sub-token"}
WORKER = {"Authorization": "Bearer wrk-token"}
ADMIN = {"Authorization": "Bearer adm-token"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def service_env(database_url: str, artifact_dir, **extra) -> dict:
    env = dict(os.environ)
    env.update({
        "BEACON_DATABASE_URL": database_url,
        "BEACON_ARTIFACT_DIR": str(artifact_dir),
        "BEACON_TOKENS": json.dumps(TOKENS),
        **{k: str(v) for k, v in extra.items()},
    })
    return env


@contextmanager
def running_service(database_url: str, artifact_dir, port: int | None = None, **extra):
    port = port or free_port()
    env = service_env(database_url, artifact_dir, BEACON_PORT=port, **extra)
    proc = subprocess.Popen([sys.executable, "-m", "service", "serve"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(url, proc)
        yield url, proc
    finally:
        stop_processes(proc)


def stop_processes(*procs: subprocess.Popen, grace: float = 10) -> None:
    """SIGTERM to each process still running, then ``grace`` seconds for each to exit before
    SIGKILL (and 10 s more to reap it; one that still will not go is left, never raised on)."""
    running = [p for p in procs if p.poll() is None]
    for proc in running:
        proc.terminate()
    for proc in running:
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                pass


def wait_for(predicate, timeout: float, what: str, logs=lambda: ""):
    """``predicate()``'s first true value, polled until ``timeout`` seconds have passed; else a
    TimeoutError naming ``what`` with ``logs()`` (the processes' output) beside it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.3)
    raise TimeoutError(f"{what} within {timeout:.0f} s\n{logs()}")


def wait_healthy(url: str, proc=None, timeout: float = 60) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError("service exited: " + proc.stderr.read().decode()[-2000:])
        try:
            if httpx.get(url + "/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise TimeoutError("service did not become healthy")


# -- calls of the API, as the tests of its routes make them (responses unchecked) --------------
SMOKE = {"preset": "smoke", "name": "t"}


def submit(client, body, **headers):
    return client.post("/api/v1/experiments", json=body, headers={**SUBMIT, **headers})


def claim(client, worker="w1", caps=()):
    return client.post("/api/v1/worker/claim", json={"worker_id": worker, "capabilities": list(caps)}, headers=WORKER)


def held(job: dict, token_headers=None, **extra) -> dict:
    """Headers of a call about a claimed job: a worker token and the claim's lease token."""
    return {**(WORKER if token_headers is None else token_headers), "X-Lease-Token": job["lease_token"], **extra}


def result_doc(job: dict, metrics: dict, **sections) -> dict:
    """A result document as a worker sends it (the service checks it against the schema)."""
    return {"kind": "localization", "spec": job["spec"], "metrics": metrics, "history": {"iteration": []},
            "timing": {"total_seconds": 1.0}, "environment": {"versions": {}, "device": "cpu", "seed": 0}, **sections}


def sign_in_form(client, token: str = "sub-token", next: str | None = None, **kwargs):
    """Sign in as a browser does: the sign-in page first (its pre-session token, in its form
    and its cookie), then the form posted with the token. ``client``: a TestClient or an
    ``httpx.Client`` on the service (either keeps the cookie)."""
    import re

    page = client.get("/ui/sign-in")
    presign = re.search(r'name="presign" value="([^"]+)"', page.text).group(1)
    data = {"token": token, "presign": presign, **({"next": next} if next is not None else {})}
    return client.post("/ui/sign-in", data=data, **kwargs)


def hand_in(client, job: dict, result: dict) -> None:
    """What a worker does at the end of a claimed job: ``result.json`` uploaded, then the
    completion with the result (both must be accepted)."""
    import hashlib
    import json

    data = json.dumps(result).encode()
    put = client.put(f"/api/v1/worker/jobs/{job['job_id']}/artifacts/result.json", content=data,
                     headers=held(job, **{"X-Checksum-Sha256": hashlib.sha256(data).hexdigest()}))
    assert put.status_code == 201, put.text
    done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                       json={"worker_id": "w1", "result": result})
    assert done.status_code == 204, done.text
