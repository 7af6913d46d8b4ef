"""HTTP client of the service (the worker never touches the database)."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import httpx


class ServiceError(Exception):
    pass


class AuthRefused(ServiceError):
    pass


class LeaseLost(ServiceError):
    pass


class ServiceClient:
    """Retries connection failures and 5xx with exponential backoff (up to ``retry_seconds``)."""

    def __init__(self, api: str, token: str | None, *, retry_seconds: float = 60.0, timeout: float = 60.0):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=api.rstrip("/"), headers=headers, timeout=timeout)
        self.retry_seconds = retry_seconds
        self._maps: dict[tuple[int, str], dict] = {}

    def close(self) -> None:
        self.http.close()

    def send(self, method: str, path: str, **kwargs) -> httpx.Response:
        """One request, retried on connection failures and 5xx; any other answer is returned."""
        delay, deadline = 0.25, time.monotonic() + self.retry_seconds
        while True:
            try:
                res = self.http.request(method, path, **kwargs)
                if res.status_code < 500:
                    return res
                problem = f"HTTP {res.status_code}"
            except httpx.TransportError as exc:
                problem = f"{type(exc).__name__}: {exc}"
            if time.monotonic() + delay > deadline:
                raise ServiceError(f"service at {self.http.base_url} unreachable ({problem}); gave up after "
                                   f"{self.retry_seconds:.0f} s")
            time.sleep(delay)
            delay = min(delay * 2, 5.0)

    def request(self, method: str, path: str, **kwargs) -> httpx.Response:
        res = self.send(method, path, **kwargs)
        if res.status_code in (401, 403):
            raise AuthRefused(f"the service refused the token ({res.status_code}: {_detail(res)})")
        if res.status_code == 409 and "/worker/jobs/" in path:
            raise LeaseLost(_detail(res))
        if res.status_code >= 400:
            raise ServiceError(f"{method} {path} -> {res.status_code}: {_detail(res)}")
        return res

    # -- worker protocol ------------------------------------------------------------------
    def claim(self, worker_id: str, capabilities: list[str]) -> dict | None:
        """The next job, with its map resolved under ``"map"`` (fetched once per map version)."""
        res = self.request("POST", "/api/v1/worker/claim", json={"worker_id": worker_id, "capabilities": capabilities})
        if res.status_code == 204:
            return None
        job = res.json()
        job["map"] = self.map(job["map_id"], job["map_version"])
        return job

    def map(self, map_id: int, version: str) -> dict:
        key = (map_id, version)
        if key not in self._maps:
            body = self.request("GET", f"/api/v1/worker/maps/{map_id}").json()
            if body["map_version"] != version:
                raise ServiceError(f"map {map_id} changed since the claim (version {body['map_version']})")
            self._maps[key] = body["map"]
        return self._maps[key]

    def heartbeat(self, job_id: int, worker_id: str, progress: float | None, metrics: list[dict]) -> dict:
        return self.request("POST", f"/api/v1/worker/jobs/{job_id}/heartbeat",
                            json={"worker_id": worker_id, "progress": progress, "metrics": metrics}).json()

    def upload(self, job_id: int, worker_id: str, name: str, path: Path) -> dict:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()

        def chunks():
            with open(path, "rb") as f:
                while block := f.read(1 << 20):
                    yield block

        headers = {"X-Worker-Id": worker_id, "X-Checksum-Sha256": digest,
                   "Content-Length": str(path.stat().st_size)}
        return self.request("PUT", f"/api/v1/worker/jobs/{job_id}/artifacts/{name}", content=chunks(),
                            headers=headers).json()

    def download_checkpoint(self, job_id: int, worker_id: str, dest: Path) -> Path:
        res = self.request("GET", f"/api/v1/worker/jobs/{job_id}/checkpoint", headers={"X-Worker-Id": worker_id})
        dest.write_bytes(res.content)
        return dest

    def complete(self, job_id: int, worker_id: str, result: dict) -> None:
        self.request("POST", f"/api/v1/worker/jobs/{job_id}/complete", json={"worker_id": worker_id, "result": result})

    def fail(self, job_id: int, worker_id: str, error: str, retryable: bool) -> None:
        self.request("POST", f"/api/v1/worker/jobs/{job_id}/fail",
                     json={"worker_id": worker_id, "error": error[:20_000], "retryable": retryable})

    def release(self, job_id: int, worker_id: str) -> None:
        self.request("POST", f"/api/v1/worker/jobs/{job_id}/release", json={"worker_id": worker_id})


def _detail(res: httpx.Response) -> str:
    try:
        return str(res.json().get("detail"))
    except ValueError:
        return res.text[:500]
