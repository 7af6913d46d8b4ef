"""Bearer tokens with scopes: ``submit`` (maps, experiments, read), ``worker`` (claim,
heartbeat, upload, complete), ``admin`` (everything). Anonymous reads can be switched on."""

from __future__ import annotations

import hashlib
import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

bearer = HTTPBearer(auto_error=False)


def _scopes_for(request: Request, credentials: HTTPAuthorizationCredentials | None) -> frozenset[str]:
    if credentials is None:
        return frozenset()
    digest = hashlib.sha256(credentials.credentials.encode()).hexdigest()
    for known, scopes in request.app.state.token_hashes.items():
        if hmac.compare_digest(known, digest):
            return scopes
    raise HTTPException(401, "invalid token", headers={"WWW-Authenticate": "Bearer"})


def require(scope: str):
    """Dependency: the caller holds ``scope`` (or admin). ``read`` also passes for submit,
    worker, or anyone when anonymous reads are on. Async because it does no I/O (a sync
    dependency would cost a thread-pool hop on every request)."""

    async def check(request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]):
        scopes = _scopes_for(request, credentials)
        if "admin" in scopes or scope in scopes:
            return scopes
        if scope == "read" and (scopes & {"submit", "worker"} or request.app.state.settings.anonymous_read):
            return scopes
        if not scopes:
            raise HTTPException(401, "authentication required", headers={"WWW-Authenticate": "Bearer"})
        raise HTTPException(403, f"token lacks the {scope!r} scope")

    return check


ReadAccess = Annotated[frozenset, Depends(require("read"))]
SubmitAccess = Annotated[frozenset, Depends(require("submit"))]
WorkerAccess = Annotated[frozenset, Depends(require("worker"))]
