"""Who is looking at a page: a server-side sign-in session, and the CSRF token its forms carry.

Signing in with a token starts a session: the cookie holds a random session id (HttpOnly: no
script reads it; SameSite=Strict: no other site's page sends it; Secure when the page came
over HTTPS); the database keeps only its SHA-256 (``web_sessions``), with the digest of the
token that began it, the session's own CSRF token, and when it began, was last seen and
expires. The cookie is not a token: sent as a Bearer header it opens nothing, and a session
reads with the scopes its token has *now*, so a token taken out of the service's settings
ends every session it began. A session ends at sign-out (its row deleted: a copied cookie
then opens nothing), ``session_hours`` after sign-in, or after ``session_idle_minutes``
without a request. Anonymous reading is on only where the service allows it, as in the API;
a worker token may not sign in: it reads nothing.

CSRF: every form that changes something carries ``csrf``, the session's random form token,
new at every sign-in: a page of another site can neither read it nor, with SameSite=Strict,
send the cookie; a request whose Origin is another site's is refused as well. The sign-in
form carries a pre-session token of its own (login CSRF). Nothing puts a token in a URL:
the sign-in form is a POST and every link is a plain path."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from datetime import timedelta

from fastapi import Request
from sqlalchemy import delete, select

from service.auth import InvalidToken, identify, refusal
from service.clock import aware, now
from service.models import WebSession
from service.ratelimit import limit_anonymous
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
# a session's last request is written at most this often (not on every page view)
TOUCH_SECONDS = 60
VIEWER_KEY = "beacon.viewer"


@dataclass(frozen=True)
class Viewer:
    """The caller of a page: a signed-in session (``session``, its row id), or anonymous."""

    scopes: frozenset
    session: int | None
    csrf: str = ""  # the session's form token ('' for anonymous readers, who change nothing)

    @property
    def signed_in(self) -> bool:
        return self.session is not None

    @property
    def can_submit(self) -> bool:
        return bool(self.scopes & {Scope.SUBMIT, Scope.ADMIN})


ANONYMOUS = Viewer(frozenset(), None)


class NotSignedIn(Exception):
    """The page needs a sign-in (no valid cookie, and anonymous reads are off)."""


class NotAllowed(Exception):
    """The caller may not do this (status, reason)."""

    def __init__(self, status: int, detail: str):
        super().__init__(detail)
        self.status, self.detail = status, detail


def _digest(value: str) -> str:
    return hashlib.sha256(value.encode()).hexdigest()


def token_scopes(request: Request, token: str) -> tuple[frozenset, str]:
    """(scopes, digest) of ``token``; raises ``InvalidToken``."""
    scopes, digest = identify(request.app.state.settings.token_hashes(), f"Bearer {token}")
    if digest is None:
        raise InvalidToken("no token")
    return scopes, digest


def start_session(request: Request, token_digest: str) -> str:
    """A new session for the token with this digest; returns the cookie's value (the session
    id, which nothing stores). Sessions already over are deleted on the way."""
    settings, moment = request.app.state.settings, now()
    cookie = secrets.token_urlsafe(32)
    with request.app.state.db.session() as session:
        session.execute(delete(WebSession).where(WebSession.expires_at < moment))
        session.add(WebSession(id_sha256=_digest(cookie), token_sha256=token_digest, csrf=secrets.token_hex(32),
                               created_at=moment, last_seen_at=moment,
                               expires_at=moment + timedelta(hours=settings.session_hours)))
    request.scope.pop(VIEWER_KEY, None)
    return cookie


def end_session(request: Request) -> None:
    """Sign-out: the cookie's session is deleted (a copy of the cookie opens nothing after)."""
    cookie = request.cookies.get(COOKIE)
    if cookie:
        with request.app.state.db.session() as session:
            session.execute(delete(WebSession).where(WebSession.id_sha256 == _digest(cookie)))
    request.scope[VIEWER_KEY] = ANONYMOUS


def viewer_of(request: Request) -> Viewer:
    """The page's caller from the cookie (looked up once per request); an unknown, expired,
    idle or revoked session counts as none, and an over one is deleted."""
    if VIEWER_KEY in request.scope:
        return request.scope[VIEWER_KEY]
    viewer = _look_up(request, request.cookies.get(COOKIE))
    request.scope[VIEWER_KEY] = viewer
    return viewer


def _look_up(request: Request, cookie: str | None) -> Viewer:
    if not cookie or len(cookie) > 200:
        return ANONYMOUS
    settings, moment = request.app.state.settings, now()
    with request.app.state.db.session() as session:
        row = session.scalar(select(WebSession).where(WebSession.id_sha256 == _digest(cookie)))
        if row is None:
            return ANONYMOUS
        idle = moment - aware(row.last_seen_at) > timedelta(minutes=settings.session_idle_minutes)
        scopes = _scopes_of(settings.token_hashes(), row.token_sha256)
        if aware(row.expires_at) <= moment or idle or scopes is None:
            session.delete(row)
            return ANONYMOUS
        if (moment - aware(row.last_seen_at)).total_seconds() > TOUCH_SECONDS:
            row.last_seen_at = moment
        return Viewer(scopes, row.id, row.csrf)


def _scopes_of(token_hashes: dict, digest: str) -> frozenset | None:
    """The scopes the token with this digest has now (None: no longer a token here)."""
    for known, scopes in token_hashes.items():
        if hmac.compare_digest(known, digest):
            return scopes
    return None


def reader(request: Request) -> Viewer:
    """The caller, who must hold the read scope (anonymous only where the service allows)."""
    viewer = viewer_of(request)
    why = refusal(viewer.scopes, Scope.READ, request.app.state.settings.anonymous_read)
    if why is not None:
        if not viewer.signed_in:
            raise NotSignedIn()
        raise NotAllowed(*why)
    if not viewer.signed_in:  # an anonymous reader: within its client's bucket (service.ratelimit)
        limit_anonymous(request)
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
