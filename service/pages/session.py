"""Who is looking at a page: the browser's sign-in cookie, and the CSRF token its forms carry.

The cookie holds the token itself (HttpOnly: no script reads it; SameSite=Strict: no other
site's page sends it; Secure when the page came over HTTPS), checked on every request as the
API checks a Bearer header (``service.auth.identify`` and ``refusal``), so the pages need the
read scope as the API does and anonymous reading is on only where the service allows it. A
worker token may not sign in: it reads nothing.

CSRF: every form that changes something carries ``csrf``, an HMAC of the session's token
digest: a page of another site can neither read it nor, with SameSite=Strict, send the cookie;
a request whose Origin is another site's is refused as well. Nothing puts a token in a URL:
the sign-in form is a POST and every link is a plain path."""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass

from fastapi import Request

from service.auth import InvalidToken, identify, refusal
from service.settings import Scope

COOKIE = "beacon_session"
CSRF_FIELD = "csrf"
# sign-in's own CSRF token: the sign-in page sets it in a cookie (SameSite=Strict, so no other
# site's page sends it) and in its form; a sign-in whose form and cookie disagree, or that
# comes from another site, signs nobody in (login CSRF: another site signing a visitor in as
# the attacker, so that what the visitor submits lands in the attacker's account)
PRESIGN_COOKIE = "beacon_presign"
PRESIGN_FIELD = "presign"
PRESIGN_SECONDS = 3600


@dataclass(frozen=True)
class Viewer:
    """The caller of a page: signed in (``digest``), or anonymous."""

    scopes: frozenset
    digest: str | None

    @property
    def signed_in(self) -> bool:
        return self.digest is not None

    @property
    def can_submit(self) -> bool:
        return bool(self.scopes & {Scope.SUBMIT, Scope.ADMIN})

    @property
    def csrf(self) -> str:
        """The form token of this session ('' for anonymous readers, who change nothing)."""
        if self.digest is None:
            return ""
        return hmac.new(self.digest.encode(), b"beacon-lab csrf v1", hashlib.sha256).hexdigest()


class NotSignedIn(Exception):
    """The page needs a sign-in (no valid cookie, and anonymous reads are off)."""


class NotAllowed(Exception):
    """The caller may not do this (status, reason)."""

    def __init__(self, status: int, detail: str):
        super().__init__(detail)
        self.status, self.detail = status, detail


def token_scopes(request: Request, token: str) -> tuple[frozenset, str]:
    """(scopes, digest) of ``token``; raises ``InvalidToken``."""
    scopes, digest = identify(request.app.state.settings.token_hashes(), f"Bearer {token}")
    if digest is None:
        raise InvalidToken("no token")
    return scopes, digest


def viewer_of(request: Request) -> Viewer:
    """The page's caller from the cookie; a stale or unknown cookie counts as none."""
    token = request.cookies.get(COOKIE)
    if token:
        try:
            scopes, digest = token_scopes(request, token)
            return Viewer(scopes, digest)
        except InvalidToken:
            pass
    return Viewer(frozenset(), None)


def reader(request: Request) -> Viewer:
    """The caller, who must hold the read scope (anonymous only where the service allows)."""
    viewer = viewer_of(request)
    why = refusal(viewer.scopes, Scope.READ, request.app.state.settings.anonymous_read)
    if why is not None:
        if not viewer.signed_in:
            raise NotSignedIn()
        raise NotAllowed(*why)
    return viewer


def same_origin(request: Request) -> bool:
    """A state-changing request came from this site's own page: an Origin (or, without
    one, a Referer) naming another host is refused."""
    origin = request.headers.get("origin") or request.headers.get("referer")
    if not origin or origin == "null":
        return origin is None
    host = request.headers.get("host", "")
    rest = origin.split("://", 1)[-1]
    return rest.split("/", 1)[0] == host


def same_site_request(request: Request) -> bool:
    """The request came from this site: its Origin (or Referer) names this host, and the
    browser's ``Sec-Fetch-Site`` (where it sends one) says ``same-origin`` or ``none``."""
    fetch_site = request.headers.get("sec-fetch-site")
    return same_origin(request) and fetch_site in (None, "same-origin", "none")


def presign_matches(request: Request, presign: str | None) -> bool:
    """The sign-in form's token is the one the sign-in page set in this browser's cookie."""
    cookie = request.cookies.get(PRESIGN_COOKIE)
    return bool(cookie and presign and hmac.compare_digest(cookie, presign))


def signed_form(request: Request, csrf: str | None) -> Viewer:
    """The caller of a form that changes something: a signed-in session whose CSRF token the
    form carries, from this site (raises ``NotAllowed`` otherwise)."""
    viewer = viewer_of(request)
    if not viewer.signed_in:
        raise NotAllowed(401, "sign in with a submit token to change anything")
    if not csrf or not hmac.compare_digest(csrf, viewer.csrf) or not same_origin(request):
        raise NotAllowed(403, "the form's CSRF token is missing or wrong: reload the page and try again")
    return viewer


def submitter(request: Request, csrf: str | None) -> Viewer:
    """The caller of a state-changing form: signed in with the submit scope (or admin), the
    form's CSRF token that of this session, from this site."""
    viewer = viewer_of(request)
    if not viewer.signed_in:
        raise NotAllowed(401, "sign in with a submit token to change anything")
    if not viewer.can_submit:
        raise NotAllowed(403, "this token lacks the 'submit' scope")
    return signed_form(request, csrf)
