"""HTTP client of the service (the worker never touches the database), and every path of
it that this package calls (``Paths``).

The worker protocol's bodies are ``beaconlib.protocol``'s models, the ones the service
validates them with: a claim is a typed ``Claim``, a heartbeat answers a ``HeartbeatReply``.
A claim hands out a random lease token; every job-scoped call shows it in the
``X-Lease-Token`` header (the service answers 409 when it does not hold the job). The
worker id travels along as a label only.

What a call raises (named apart from the service's own ``service.errors``, which are the
answers seen from the other side):

    ClientError          a call that did not succeed: the method, path, status and reason
     ├── AuthRefused     401 / 403: no token, a refused one, or one without the scope
     ├── LeaseGone       409 on a job's call: the lease no longer holds the job
     └── Unreachable     connection failures or 5xx until the retries ran out

The worker package's other errors are about local things: ``runner.CheckpointError``,
``specfile.SpecFileError``, ``devices.DeviceError``, ``slurm.LaunchError``."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx

from beaconlib import protocol

_CHUNK = 1 << 20
API = protocol.API_BASE


class Paths:
    """Every path of the service that the worker and the command line call."""

    HEALTH = "/healthz"  # answers 200 once the service is up (no token)
    CLAIM = protocol.worker_path(protocol.CLAIM_ROUTE)
    MAPS = f"{API}/maps"
    MAP_UPLOAD = f"{API}/maps/upload"
    RUNS = f"{API}/runs"
    EXPERIMENTS = f"{API}/experiments"
    DATASETS = f"{API}/datasets"
    LEADERBOARD = f"{API}/leaderboard"

    @staticmethod
    def worker_map(map_id: int) -> str:
        return protocol.worker_path(protocol.MAP_ROUTE, map_id=map_id)

    @staticmethod
    def map(ref: str | int) -> str:
        return f"{API}/maps/{ref}"

    @staticmethod
    def run(run_id: int, tail: str = "") -> str:
        """A run, or one of its calls (``cancel``, ``artifacts``, ``artifacts/NAME``, ``error-map``...)."""
        return f"{API}/runs/{run_id}" + (f"/{tail}" if tail else "")

    @staticmethod
    def experiment(experiment_id: int, tail: str = "") -> str:
        return f"{API}/experiments/{experiment_id}" + (f"/{tail}" if tail else "")

    @staticmethod
    def dataset(ref: str | int) -> str:
        return f"{API}/datasets/{ref}"


class ClientError(Exception):
    """A call to the service that did not succeed (a refusal, with the service's reason)."""


class AuthRefused(ClientError):
    """No token, a refused token, or a token without the call's scope (401, 403)."""


class LeaseGone(ClientError):
    """The service no longer holds the job for this lease (409 on a job's call): expired,
    reassigned, finished or cancelled. The worker drops the job."""


class Unreachable(ClientError):
    """Connection failures or 5xx answers until the retry budget ran out."""


@dataclass(frozen=True)
class Lease:
    """One claim of one job: its id and the token that proves this worker holds it."""

    job_id: int
    token: str
    worker_id: str

    @classmethod
    def of(cls, claim: protocol.Claim, worker_id: str) -> Lease:
        return cls(job_id=claim.job_id, token=claim.lease_token, worker_id=worker_id)

    @property
    def headers(self) -> dict[str, str]:
        return {protocol.LEASE_HEADER: self.token, protocol.WORKER_HEADER: self.worker_id}

    def path(self, route: str, **params) -> str:
        """The path of one of the held job's calls (``protocol.HEARTBEAT_ROUTE``...)."""
        return protocol.worker_path(route, job_id=self.job_id, **params)


def one_line(text: str, limit: int = protocol.MAX_ERROR_CHARS) -> str:
    """``text`` on one line (whitespace runs become one space), at most ``limit`` characters."""
    line = " ".join(str(text).split()) or "(no message)"
    return line if len(line) <= limit else line[: limit - 3] + "..."


def bounded(text: str, limit: int = protocol.MAX_TRACEBACK_CHARS) -> str:
    """``text`` within ``limit`` characters: its head (the frames of a traceback) and its
    tail (the exception), with what was cut named between them."""
    if len(text) <= limit:
        return text
    keep = (limit - 64) // 2
    return f"{text[:keep]}\n... [{len(text) - 2 * keep} characters cut] ...\n{text[-keep:]}"


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_CHUNK):
            digest.update(block)
    return digest.hexdigest()


def _file_chunks(path: Path) -> Iterator[bytes]:
    with open(path, "rb") as f:
        while block := f.read(_CHUNK):
            yield block


class ServiceClient:
    """Retries connection failures and 5xx with exponential backoff (up to ``retry_seconds``)."""

    def __init__(self, api: str, token: str | None, *, retry_seconds: float = 60.0, timeout: float = 60.0,
                 on_retry: Callable[[str, float], None] | None = None):
        """``on_retry(problem, seconds_left)`` is told of every failed attempt that will be
        retried, at once (a command line shows it rather than waiting in silence)."""
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=api.rstrip("/"), headers=headers, timeout=timeout)
        self.has_token = bool(token)
        self.retry_seconds = retry_seconds
        self.on_retry = on_retry
        self._maps: dict[tuple[int, str], dict] = {}

    def close(self) -> None:
        self.http.close()

    def send(self, method: str, path: str, *, content_factory: Callable[[], object] | None = None,
             **kwargs) -> httpx.Response:
        """One request, retried on connection failures and 5xx; any other answer is returned.

        ``content_factory`` makes the body afresh for every attempt (a streamed file must be
        re-opened: a retry of a consumed generator would send nothing)."""
        delay, deadline = 0.25, time.monotonic() + self.retry_seconds
        while True:
            if content_factory is not None:
                kwargs["content"] = content_factory()
            try:
                res = self.http.request(method, path, **kwargs)
                if res.status_code < 500:
                    return res
                problem = f"HTTP {res.status_code}"
            except httpx.TransportError as exc:
                problem = f"{type(exc).__name__}: {exc}"
            if time.monotonic() + delay > deadline:
                raise Unreachable(f"service at {self.http.base_url} unreachable ({problem}); gave up after "
                                  f"{self.retry_seconds:.0f} s")
            if self.on_retry is not None:
                self.on_retry(problem, deadline - time.monotonic())
            time.sleep(delay)
            delay = min(delay * 2, 5.0)

    def request(self, method: str, path: str, **kwargs) -> httpx.Response:
        return self.checked(self.send(method, path, **kwargs), method, path)

    def checked(self, res: httpx.Response, method: str, path: str) -> httpx.Response:
        """``res`` if it is a success; else the error it means: ``AuthRefused`` (no token,
        a refused token, or a token without the scope, with the service's reason),
        ``LeaseGone`` (409 on a job), ``ClientError``."""
        if res.status_code == 401 and not self.has_token:
            raise AuthRefused(f"no token given, and the service at {self.http.base_url} needs one: pass --token, "
                              "set BEACON_TOKEN, or start a local service with `beacon-lab up` (it keeps one)")
        if res.status_code == 401:
            raise AuthRefused(f"the service at {self.http.base_url} refused the token: {_detail(res)}")
        if res.status_code == 403:
            raise AuthRefused(f"the service accepted the token but refused the call: {_detail(res)}")
        if res.status_code == 409 and "/worker/jobs/" in path:
            raise LeaseGone(_detail(res))
        if res.status_code >= 400:
            raise ClientError(f"{method} {path} -> {res.status_code}: {_detail(res)}")
        return res

    # -- worker protocol ------------------------------------------------------------------
    def claim(self, worker_id: str, capabilities: list[str]) -> protocol.Claim | None:
        """The next job (its map: :meth:`map`, once the job is held, so a map problem fails
        that job); None when none is queued."""
        claims = self.claim_group(worker_id, capabilities, 1)
        return claims[0] if claims else None

    def claim_group(self, worker_id: str, capabilities: list[str], max_jobs: int) -> list[protocol.Claim]:
        """Up to ``max_jobs`` jobs of one sweep that can train as one model (the first is
        the best queued job), each a claim with its own lease; [] when none is queued."""
        body = protocol.ClaimRequest(worker_id=worker_id, capabilities=capabilities, max_jobs=max_jobs)
        res = self.request("POST", Paths.CLAIM, json=body.model_dump(exclude_defaults=True))
        if res.status_code == 204:
            return []
        return protocol.GroupClaim.model_validate(res.json()).claims()

    def map(self, map_id: int, version: str) -> dict:
        """A map in the JSON map format, fetched once per map version."""
        key = (map_id, version)
        if key not in self._maps:
            answer = protocol.WorkerMap.model_validate(self.request("GET", Paths.worker_map(map_id)).json())
            if answer.map_version != version:
                raise ClientError(f"map {map_id} changed since the claim (version {answer.map_version})")
            self._maps[key] = answer.map
        return self._maps[key]

    def heartbeat(
        self, lease: Lease, progress: float | None, metrics: list[dict | protocol.MetricPoint]
    ) -> protocol.HeartbeatReply:
        """Renew the lease and send metric points; a point the service would refuse (NaN, a
        coerced number) is a ``pydantic.ValidationError`` here, before anything is sent."""
        body = protocol.Heartbeat(worker_id=lease.worker_id, progress=progress, metrics=metrics)
        res = self.request("POST", lease.path(protocol.HEARTBEAT_ROUTE), headers=lease.headers, json=body.model_dump())
        return protocol.HeartbeatReply.model_validate(res.json())

    def upload(self, lease: Lease, name: str, path: Path) -> dict:
        """PUT one artifact, streamed from disk; every attempt re-opens the file."""
        path = Path(path)
        headers = {**lease.headers, protocol.CHECKSUM_HEADER: file_sha256(path),
                   "Content-Length": str(path.stat().st_size)}
        return self.request("PUT", lease.path(protocol.ARTIFACT_ROUTE, name=name), headers=headers,
                            content_factory=lambda: _file_chunks(path)).json()

    def download_checkpoint(self, lease: Lease, dest: Path) -> Path:
        res = self.request("GET", lease.path(protocol.CHECKPOINT_ROUTE), headers=lease.headers)
        Path(dest).write_bytes(res.content)
        return Path(dest)

    def dataset_files(self, lease: Lease, dataset_id: int, dest_dir: Path) -> tuple[Path, Path]:
        """The held job's survey dataset as ``dest_dir/points.csv`` and
        ``dest_dir/transmitters.csv`` (the generic CSV pair), each checked against the digest
        the service sends (``X-Checksum-Sha256``)."""
        dest_dir = Path(dest_dir)
        dest_dir.mkdir(parents=True, exist_ok=True)
        paths = []
        for name in ("points", "transmitters"):
            res = self.request(
                "GET", lease.path(protocol.DATASET_FILE_ROUTE, dataset_id=dataset_id, name=name), headers=lease.headers
            )
            expected = res.headers.get(protocol.CHECKSUM_HEADER)
            if expected != hashlib.sha256(res.content).hexdigest():
                raise ClientError(f"dataset {dataset_id}'s {name} file does not match its checksum ({expected})")
            path = dest_dir / f"{name}.csv"
            path.write_bytes(res.content)
            paths.append(path)
        return paths[0], paths[1]

    def complete(self, lease: Lease, result: dict) -> None:
        """Hand in the result document: the service keeps it as the run's ``result.json``
        (the result travels once, in this body)."""
        body = protocol.Completion(worker_id=lease.worker_id, result=result)
        self.request("POST", lease.path(protocol.COMPLETE_ROUTE), headers=lease.headers, json=body.model_dump())

    def fail(self, lease: Lease, error: str, retryable: bool, traceback: str | None = None) -> None:
        """``error`` goes as one line of at most 1000 characters; ``traceback`` (at most
        100,000 characters) is kept by the service for administrators."""
        body = protocol.Failure(
            worker_id=lease.worker_id,
            error=one_line(error),
            retryable=retryable,
            traceback=bounded(traceback) if traceback else None,
        )
        self.request(
            "POST", lease.path(protocol.FAIL_ROUTE), headers=lease.headers, json=body.model_dump(exclude_none=True)
        )

    def release(self, lease: Lease) -> None:
        body = protocol.WorkerBody(worker_id=lease.worker_id)
        self.request("POST", lease.path(protocol.RELEASE_ROUTE), headers=lease.headers, json=body.model_dump())


def _detail(res: httpx.Response) -> str:
    try:
        return str(res.json().get("detail"))
    except (ValueError, AttributeError):
        return res.text[:500]
