"""Bearer tokens with scopes: ``submit`` (maps, experiments, reads), ``worker`` (the worker
protocol only), ``admin`` (everything, including checkpoints and tracebacks). Anonymous
reads can be switched on. Tokens are compared as SHA-256 digests.

``Authenticate`` runs before the application sees the request, so a request that carries
a body and no valid token for its route is refused (401/403) before one byte of the body
is read or parsed. The route dependencies (``require``) then check the exact scope."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.settings import token_digest

bearer = HTTPBearer(auto_error=False)
SCOPES_KEY, TOKEN_KEY = "beacon.scopes", "beacon.token"
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


class InvalidToken(Exception):
    pass


def identify(token_hashes: dict[str, frozenset[str]], authorization: str | None) -> tuple[frozenset[str], str | None]:
    """(scopes, token digest) of an Authorization header; no header: no scopes."""
    if not authorization:
        return frozenset(), None
    kind, _, token = authorization.partition(" ")
    if kind.lower() != "bearer" or not token.strip():
        raise InvalidToken("the Authorization header must be 'Bearer <token>'")
    digest = token_digest(token.strip())
    for known, scopes in token_hashes.items():
        if hmac.compare_digest(known, digest):
            return scopes, digest
    raise InvalidToken("invalid token")


def refusal(scopes: frozenset[str], needed: str, anonymous_read: bool) -> tuple[int, str] | None:
    """Why ``scopes`` may not do what needs ``needed`` (status, reason), or None. ``read`` is
    open to submit tokens, and to anyone when anonymous reads are on; a worker token reaches
    the worker endpoints only."""
    if "admin" in scopes or needed in scopes:
        return None
    if needed == "read" and ("submit" in scopes or (anonymous_read and not scopes)):
        return None
    if not scopes:
        return 401, "authentication required: send 'Authorization: Bearer <token>'"
    return 403, f"token lacks the {needed!r} scope"


def route_scope(method: str, path: str) -> str | None:
    """The scope a request with a body needs, known from its method and path alone."""
    if method not in WRITE_METHODS or not path.startswith("/api/"):
        return None
    return "worker" if path.startswith("/api/v1/worker/") else "submit"


class Authenticate:
    """Plain ASGI, outermost: identifies the caller once per request (the dependencies read
    the result) and refuses a write without the route's scope before its body is read."""

    def __init__(self, app, token_hashes: dict[str, frozenset[str]], anonymous_read: bool):
        self.app, self.token_hashes, self.anonymous_read = app, token_hashes, anonymous_read

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        authorization = next((v.decode("latin-1") for k, v in scope["headers"] if k == b"authorization"), None)
        try:
            scopes, digest = identify(self.token_hashes, authorization)
        except InvalidToken as exc:
            return await _refuse(scope, receive, send, 401, str(exc))
        scope[SCOPES_KEY], scope[TOKEN_KEY] = scopes, digest
        needed = route_scope(scope["method"], scope["path"])
        if needed is not None and (why := refusal(scopes, needed, self.anonymous_read)) is not None:
            return await _refuse(scope, receive, send, *why)
        return await self.app(scope, receive, send)


async def _refuse(scope, receive, send, status: int, detail: str) -> None:
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    # "Connection: close": the unread body is not drained, the connection just ends
    response = JSONResponse({"detail": detail}, status, headers={**(headers or {}), "Connection": "close"})
    await response(scope, receive, send)


def require(scope: str):
    """Dependency: the caller holds ``scope`` (or admin); see ``refusal``. Async because it
    does no I/O (a sync dependency would cost a thread-pool hop on every request)."""

    async def check(request: Request, _credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]):
        scopes = request.scope.get(SCOPES_KEY, frozenset())
        why = refusal(scopes, scope, request.app.state.settings.anonymous_read)
        if why is not None:
            status, detail = why
            raise HTTPException(status, detail, headers={"WWW-Authenticate": "Bearer"} if status == 401 else None)
        return scopes

    return check


def token_of(request: Request) -> str | None:
    """The caller's token digest (scopes idempotency keys to the token that used them)."""
    return request.scope.get(TOKEN_KEY)


ReadAccess = Annotated[frozenset, Depends(require("read"))]
SubmitAccess = Annotated[frozenset, Depends(require("submit"))]
WorkerAccess = Annotated[frozenset, Depends(require("worker"))]
