"""Bearer tokens with scopes: ``submit`` (maps, experiments, reads), ``worker`` (the worker
protocol only), ``admin`` (everything, including checkpoints and tracebacks). Anonymous
reads can be switched on. Tokens are compared as SHA-256 digests.

``Authenticate`` runs before the application sees the request, so a request that carries
a body and no valid token for its route is refused (401/403) before one byte of the body
is read or parsed. The route dependencies (``require``) then check the exact scope."""

from __future__ import annotations

import hmac
from collections.abc import Iterable, Iterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi.dependencies.models import Dependant
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.errors import Forbidden, Unauthorized
from service.params import API_PREFIX
from service.ratelimit import limit_anonymous
from service.settings import Scope, token_digest

bearer = HTTPBearer(auto_error=False)
SCOPES_KEY, TOKEN_KEY = "beacon.scopes", "beacon.token"
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


class InvalidToken(Exception):
    pass


def identify(token_hashes: dict[str, frozenset[Scope]],
             authorization: str | None) -> tuple[frozenset[Scope], str | None]:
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


def refusal(scopes: frozenset[Scope], needed: Scope, anonymous_read: bool) -> tuple[int, str] | None:
    """Why ``scopes`` may not do what needs ``needed`` (status, reason), or None. ``read`` is
    open to submit tokens, and to anyone when anonymous reads are on; a worker token reaches
    the worker endpoints only."""
    if Scope.ADMIN in scopes or needed in scopes:
        return None
    if needed == Scope.READ and (Scope.SUBMIT in scopes or (anonymous_read and not scopes)):
        return None
    if not scopes:
        return 401, "authentication required: send 'Authorization: Bearer <token>'"
    return 403, f"token lacks the {str(needed)!r} scope"


def route_scope(method: str, path: str) -> Scope | None:
    """The scope a request with a body needs, known from its method and path alone (any
    path under ``/api/``, whatever its version, is the API's)."""
    if method not in WRITE_METHODS or not path.startswith("/api/"):
        return None
    return Scope.WORKER if path.startswith(f"{API_PREFIX}/worker/") else Scope.SUBMIT


class Authenticate:
    """Plain ASGI, outermost: identifies the caller once per request (the dependencies read
    the result) and refuses a write without the route's scope before its body is read."""

    def __init__(self, app, token_hashes: dict[str, frozenset[Scope]], anonymous_read: bool):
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


def require(scope: Scope):
    """Dependency: the caller holds ``scope`` (or admin); see ``refusal``. Async because it
    does no I/O (a sync dependency would cost a thread-pool hop on every request). The
    scope is checked to be a ``Scope`` when the app is made (``check_route_scopes``)."""

    async def check(request: Request, _credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]):
        scopes = request.scope.get(SCOPES_KEY, frozenset())
        why = refusal(scopes, scope, request.app.state.settings.anonymous_read)
        if why is not None:
            status, detail = why
            raise (Unauthorized if status == 401 else Forbidden)(detail)
        if not scopes:  # an anonymous reader: within its client's bucket (service.ratelimit)
            limit_anonymous(request)
        return scopes

    check.required_scope = scope
    return check


def required_scopes(dependant: Dependant) -> Iterator[object]:
    """The scopes ``require`` dependencies ask for, at any depth under ``dependant``."""
    for dependency in dependant.dependencies:
        if hasattr(dependency.call, "required_scope"):
            yield dependency.call.required_scope
        yield from required_scopes(dependency)


def check_route_scopes(routes: Iterable, prefix: str = "") -> None:
    """Every scope a route requires is a declared ``Scope`` (a misspelt one would refuse
    every caller, admin tokens aside): raises ``RuntimeError`` naming the route if not.
    ``prefix``: what the routes' paths will be mounted under."""
    declared = {s.value for s in Scope}
    for route in routes:
        if not isinstance(route, APIRoute):
            continue
        for scope in required_scopes(route.dependant):
            if not isinstance(scope, str) or str(scope) not in declared:
                raise RuntimeError(f"{sorted(route.methods)} {prefix}{route.path} requires the scope {scope!r}, "
                                   f"which is not declared; scopes are {', '.join(Scope)}")


def token_of(request: Request) -> str | None:
    """The caller's token digest (scopes idempotency keys to the token that used them)."""
    return request.scope.get(TOKEN_KEY)


ReadAccess = Annotated[frozenset, Depends(require(Scope.READ))]
SubmitAccess = Annotated[frozenset, Depends(require(Scope.SUBMIT))]
WorkerAccess = Annotated[frozenset, Depends(require(Scope.WORKER))]
AdminAccess = Annotated[frozenset, Depends(require(Scope.ADMIN))]
