"""The service's errors, each with its HTTP status. Data access, the queue, the artifact
store and the routers raise them; one handler (``service.app``) renders every one as
``{"detail": ...}`` with the class's status, so no router translates them by hand.

``detail`` is a message, or for a 422 a list of FastAPI-style error entries
(``{"loc": [...], "msg": ..., "type": ...}``, ``loc`` being the field's path) like those of
request validation; a ``beaconlib.BeaconLabError`` gives its ``loc`` as data, which the
router prefixes with where the value was (``["body", "spec", ...]``).

    ServiceError (500)
     ├── Unauthorized (401)        no credentials where the route needs some
     ├── Forbidden (403)           the token lacks the scope, or the file is private
     ├── NotFound (404)
     ├── Conflict (409)            contradicts what is stored
     │    └── LeaseLost            the lease token does not hold the job
     ├── PayloadTooLarge (413)     more than a limit allows
     ├── Invalid (422)             refused past request validation: error entries
     │    ├── SpecInvalid          a submitted spec or sweep that cannot be queued
     │    └── ArtifactError        a bad artifact name or checksum
     ├── StoreUnavailable (503)    the artifact store cannot be written
     └── Busy (503)                too many uploads read at once: retry later

The worker's client raises its own, named apart (``worker.client.ClientError``,
``LeaseGone``); the two packages never import each other."""

from __future__ import annotations

from collections.abc import Iterable
from typing import ClassVar, TypeVar


class ServiceError(Exception):
    status: ClassVar[int] = 500
    headers: ClassVar[dict[str, str] | None] = None

    def __init__(self, detail: str | list[dict]):
        super().__init__(detail if isinstance(detail, str) else "; ".join(str(e.get("msg")) for e in detail))
        self.detail = detail


class Unauthorized(ServiceError):
    """No credentials where the route needs some."""

    status = 401
    headers = {"WWW-Authenticate": "Bearer"}


class Forbidden(ServiceError):
    """The caller's token lacks the scope (or the file is private)."""

    status = 403


T = TypeVar("T")


class NotFound(ServiceError):
    status = 404

    @classmethod
    def unless(cls, found: T | None, what: str) -> T:
        """``found``, or a 404 saying ``what`` was not found (a lookup's one shape)."""
        if found is None:
            raise cls(f"{what} not found")
        return found


class Conflict(ServiceError):
    """The request contradicts what is stored (a name taken, a run already finished)."""

    status = 409


class LeaseLost(Conflict):
    """The lease token does not hold the job (expired, reassigned, finished, or never this
    caller's)."""


class PayloadTooLarge(ServiceError):
    """More than a limit allows: bytes of a body, points of a heartbeat, the cost of a file
    (``over``: an entry naming the bound)."""

    status = 413

    @classmethod
    def over(cls, loc: Iterable, msg: str, limit: str) -> PayloadTooLarge:
        """One entry like a 422's, whose ``ctx.limit`` names the bound (``svg_elements``)."""
        return cls([entry(loc, msg, "limit_exceeded", limit=limit)])


def entry(loc: Iterable, msg: str, type: str = "value_error", **ctx) -> dict:
    """One error entry as FastAPI's request validation writes them (every 422 and a 413's):
    ``loc`` the field's path, ``msg`` what is wrong, ``type``, and ``ctx`` where given."""
    out = {"loc": list(loc), "msg": msg, "type": type}
    if ctx:
        out["ctx"] = ctx
    return out


class Invalid(ServiceError):
    """A value the checks past request validation refuse: ``errors`` are error entries."""

    status = 422

    def __init__(self, errors: list[dict]):
        super().__init__(errors)
        self.errors = errors

    @classmethod
    def at(cls, loc: Iterable, msg: str) -> Invalid:
        """One entry: ``loc`` is the field's path (``["body", "result", "spec"]``)."""
        return cls([entry(loc, msg)])

    @classmethod
    def of(cls, errors: Iterable[dict], prefix: Iterable = ()) -> Invalid:
        """A pydantic ``ValidationError``'s entries, their paths under ``prefix``."""
        prefix = list(prefix)
        return cls([entry([*prefix, *e["loc"]], e["msg"], e["type"]) for e in errors])


class SpecInvalid(Invalid):
    """A submitted experiment whose spec or sweep cannot be queued."""


class ArtifactError(Invalid):
    """The upload itself is wrong: a bad name, a bad or mismatching checksum."""

    def __init__(self, loc: Iterable, msg: str):
        super().__init__([entry(loc, msg)])


class StoreUnavailable(ServiceError):
    """The artifact store cannot be written (not the client's fault)."""

    status = 503


class Busy(ServiceError):
    """The service is already reading as many uploads as it reads at once: retry later."""

    status = 503
    headers = {"Retry-After": "5"}


class TooManyRequests(ServiceError):
    """An anonymous reader past its bucket (``service.ratelimit``); ``Retry-After`` says when."""

    status = 429

    def __init__(self, detail: str, retry_after: int):
        super().__init__(detail)
        self.headers = {"Retry-After": str(retry_after)}
