"""Content-addressed artifact files: ``<dir>/<sha[:2]>/<sha>``; names are validated."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from collections.abc import AsyncIterator
from pathlib import Path

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,199}$")
CONTENT_TYPES = {".json": "application/json", ".rrd": "application/vnd.rerun.rrd",
                 ".png": "image/png", ".pt": "application/octet-stream"}


class ArtifactError(ValueError):
    pass


def validate_name(name: str) -> str:
    if not NAME_RE.match(name) or ".." in name:
        raise ArtifactError("artifact name must be 1-200 of [A-Za-z0-9._-], no path separators or '..'")
    return name


def content_type(name: str) -> str:
    return CONTENT_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


class ArtifactStore:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, sha256: str) -> Path:
        if not re.fullmatch(r"[0-9a-f]{64}", sha256):
            raise ArtifactError("bad digest")
        return self.root / sha256[:2] / sha256

    async def save_stream(self, chunks: AsyncIterator[bytes], max_bytes: int,
                          expected_sha256: str | None = None) -> tuple[str, int]:
        """Stream to a temporary file, enforcing the size cap and the checksum, then move
        it into place (atomic: a failed upload leaves nothing behind)."""
        digest, size = hashlib.sha256(), 0
        fd, tmp = tempfile.mkstemp(dir=self.root, prefix=".upload-")
        try:
            with os.fdopen(fd, "wb") as out:
                async for chunk in chunks:
                    size += len(chunk)
                    if size > max_bytes:
                        raise ArtifactError(f"artifact larger than the limit of {max_bytes} bytes")
                    digest.update(chunk)
                    out.write(chunk)
            sha = digest.hexdigest()
            if expected_sha256 is not None and expected_sha256.lower() != sha:
                raise ArtifactError("checksum mismatch: the upload does not match X-Checksum-Sha256")
            final = self.path(sha)
            final.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp, final)
            return sha, size
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
