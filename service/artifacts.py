"""Content-addressed artifact files: ``<dir>/<sha[:2]>/<sha>``; names are validated.

Checkpoints and tracebacks are private: only an admin token (or the worker holding the
job's lease, for the checkpoint) may read them; they are never listed to anonymous readers."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import threading
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

from beaconlib import protocol
from service.errors import ArtifactError, StoreUnavailable
from service.settings import Scope

# fullmatch, never match with "$": "$" also matches before a final newline ("result.json\n")
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,199}")
DIGEST_RE = re.compile(r"[0-9a-f]{64}")
CONTENT_TYPES = {".json": "application/json", ".rrd": "application/vnd.rerun.rrd",
                 ".png": "image/png", ".pt": "application/octet-stream", ".txt": "text/plain; charset=utf-8"}
PRIVATE = frozenset({protocol.CHECKPOINT_FILE, protocol.TRACEBACK_FILE})
UPLOAD_PREFIX = ".upload-"
# where a refused name or checksum was in the request (the 422's ``loc``)
NAME_LOC, CHECKSUM_LOC = ("path", "name"), ("header", protocol.CHECKSUM_HEADER)


# who sees what of the files (one rule, the API's and the pages'): a submit or admin token sees
# who ran a job and the names of the private files; only an admin token reads them
TRUSTED = frozenset({Scope.SUBMIT, Scope.ADMIN})


def trusted(scopes: frozenset) -> bool:
    """Submit and admin tokens see who ran a job and which private files a run has;
    anonymous readers do not."""
    return bool(scopes & TRUSTED)


def listed(name: str, scopes: frozenset) -> bool:
    """Whether a run's file of this name is listed to a caller with ``scopes``."""
    return name not in PRIVATE or trusted(scopes)


def readable(name: str, scopes: frozenset) -> str | None:
    """Why a caller with ``scopes`` may not read a run's file of this name (None: it may)."""
    if name in PRIVATE and Scope.ADMIN not in scopes:
        return f"{name} is private: only an admin token may read it"
    return None


def validate_name(name: str) -> str:
    if not NAME_RE.fullmatch(name) or ".." in name:
        raise ArtifactError(NAME_LOC, "artifact name must be 1-200 of [A-Za-z0-9._-], no path separators or '..'")
    return name


def validate_checksum(checksum: str | None) -> str:
    if checksum is None or not DIGEST_RE.fullmatch(checksum.lower()):
        raise ArtifactError(CHECKSUM_LOC, "X-Checksum-Sha256 is required: the hex SHA-256 of the body (64 characters)")
    return checksum.lower()


def content_type(name: str) -> str:
    return CONTENT_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


class ArtifactStore:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, sha256: str) -> Path:
        if not DIGEST_RE.fullmatch(sha256):
            raise ValueError(f"not a SHA-256 hex digest: {sha256!r}")  # digests come from the store
        return self.root / sha256[:2] / sha256

    async def save_stream(self, chunks: AsyncIterator[bytes], expected_sha256: str) -> tuple[str, int]:
        """Stream to a temporary file, then move it into place once its SHA-256 matches the
        declared one (atomic: a failed upload leaves nothing behind). The size cap is the
        body limit's, on the bytes read."""
        digest, size = hashlib.sha256(), 0
        fd, tmp = self._temporary()
        try:
            try:
                with os.fdopen(fd, "wb") as out:
                    async for chunk in chunks:
                        size += len(chunk)
                        digest.update(chunk)
                        out.write(chunk)
            except OSError as exc:
                raise _unavailable(exc) from None
            sha = digest.hexdigest()
            if expected_sha256 != sha:
                raise ArtifactError(CHECKSUM_LOC, "checksum mismatch: the upload does not match X-Checksum-Sha256")
            self._keep(tmp, sha)
            return sha, size
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def save_bytes(self, data: bytes) -> tuple[str, int]:
        """``data`` as a file of the store, the same way an upload is kept."""
        sha = hashlib.sha256(data).hexdigest()
        fd, tmp = self._temporary()
        try:
            try:
                with os.fdopen(fd, "wb") as out:
                    out.write(data)
            except OSError as exc:
                raise _unavailable(exc) from None
            self._keep(tmp, sha)
            return sha, len(data)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def _temporary(self) -> tuple[int, str]:
        try:
            return tempfile.mkstemp(dir=self.root, prefix=UPLOAD_PREFIX)
        except OSError as exc:
            raise _unavailable(exc) from None

    def _keep(self, tmp: str, sha: str) -> None:
        """Move a written temporary file to its content address (atomic)."""
        final = self.path(sha)
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp, final)
        except OSError as exc:
            raise _unavailable(exc) from None

    def collect(self, referenced: Callable[[], set[str]], grace_seconds: float) -> int:
        """Delete files (and abandoned temporary uploads) older than ``grace_seconds`` that no
        row references. The candidates are listed first and ``referenced()`` asked after, so
        a file's row had the whole grace period to be committed: an upload in flight (its
        file is written before its row) is never taken. Returns how many were deleted."""
        cutoff, deleted = time.time() - grace_seconds, 0
        candidates = [p for p in self.root.glob("*/*") if DIGEST_RE.fullmatch(p.name) and _older(p, cutoff)]
        keep = referenced() if candidates else set()
        for path in candidates:
            if path.name not in keep:
                deleted += _unlink_if_older(path, cutoff)
        for path in self.root.glob(UPLOAD_PREFIX + "*"):
            deleted += _unlink_if_older(path, time.time() - max(grace_seconds, 86_400.0))
        return deleted


class BuiltFiles:
    """Files built on request from what is stored (an experiment's recording), kept in
    ``root`` by the fingerprint of what they were built from: a second request for the same
    fingerprint streams the file (no build, no memory), and a process builds one at a time
    (a burst of requests costs one build's memory, not one each). The ``keep`` files used
    last stay; older ones are deleted. Outside the content-addressed layout: the store's
    collection never sees them."""

    def __init__(self, root: Path, suffix: str, keep: int = 32):
        self.root, self.suffix, self.keep = Path(root), suffix, keep
        self.root.mkdir(parents=True, exist_ok=True)
        self.lock = threading.Lock()

    def path(self, fingerprint: str) -> Path:
        return self.root / (hashlib.sha256(fingerprint.encode()).hexdigest() + self.suffix)

    def get(self, fingerprint: str) -> Path | None:
        path = self.path(fingerprint)
        try:
            os.utime(path)  # used now: the last to go
        except FileNotFoundError:
            return None
        return path

    def get_or_build(self, fingerprint: str, build: Callable[[], bytes]) -> Path:
        """The file for ``fingerprint``, built by ``build()`` if no process has built it yet."""
        if (path := self.get(fingerprint)) is not None:
            return path
        with self.lock:
            if (path := self.get(fingerprint)) is not None:
                return path
            data = build()
            path = self.path(fingerprint)
            try:
                fd, tmp = tempfile.mkstemp(dir=self.root, prefix=UPLOAD_PREFIX)
                with os.fdopen(fd, "wb") as out:
                    out.write(data)
                os.replace(tmp, path)
            except OSError as exc:
                raise _unavailable(exc) from None
            self._trim()
            return path

    def _trim(self) -> None:
        files = sorted(self.root.glob("*" + self.suffix), key=_mtime)
        for old in files[:-self.keep]:
            old.unlink(missing_ok=True)


def _unavailable(exc: OSError) -> StoreUnavailable:
    return StoreUnavailable(f"artifact store not writable: {exc.strerror}")


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except FileNotFoundError:
        return 0.0


def _older(path: Path, cutoff: float) -> bool:
    try:
        return path.stat().st_mtime <= cutoff
    except FileNotFoundError:
        return False


def _unlink_if_older(path: Path, cutoff: float) -> int:
    try:
        if path.stat().st_mtime <= cutoff:
            path.unlink()
            return 1
    except FileNotFoundError:
        pass
    return 0
