"""The sign-in and sign-out pages (server-side sessions: ``service.pages.session``)."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Form, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse

from service.auth import InvalidToken
from service.pages.common import ROOT, render, router
from service.pages.session import (
    ANONYMOUS,
    COOKIE,
    PRESIGN_COOKIE,
    PRESIGN_SECONDS,
    end_session,
    presign_matches,
    same_site_request,
    signed_form,
    start_session,
    token_scopes,
)
from service.settings import Scope

# -- sign in and out ----------------------------------------------------------------------------

def safe_next(target: str | None) -> str:
    """Only a path of these pages (never another site, never a scheme-relative URL)."""
    if target and target.startswith(ROOT + "/") and not target.startswith("//") and "\\" not in target:
        return target
    return f"{ROOT}/experiments"


@router.get("")
def home():
    return RedirectResponse(f"{ROOT}/experiments", status_code=303)


def _sign_in_form(request: Request, status_code: int = 200, **context):
    """The sign-in page with a fresh pre-session token in its form and its cookie."""
    presign = secrets.token_urlsafe(32)
    response = render(request, ANONYMOUS, "sign_in.html", status_code=status_code, presign=presign, **context)
    response.set_cookie(PRESIGN_COOKIE, presign, max_age=PRESIGN_SECONDS, httponly=True, samesite="strict",
                        path=f"{ROOT}/sign-in", secure=request.url.scheme == "https")
    return response


@router.get("/sign-in", response_class=HTMLResponse)
def sign_in_page(request: Request, next: Annotated[str | None, Query(max_length=500)] = None):
    return _sign_in_form(request, next=safe_next(next), error=None)


@router.post("/sign-in")
def sign_in(request: Request, token: Annotated[str, Form(max_length=500)] = "",
            next: Annotated[str, Form(max_length=500)] = "",
            presign: Annotated[str, Form(max_length=200)] = ""):
    """A token that may read starts a session, whose id is kept in an HttpOnly,
    SameSite=Strict cookie; only a sign-in from this site's own sign-in page (its pre-session
    token, its origin) signs anyone in."""
    if not same_site_request(request) or not presign_matches(request, presign):
        return _sign_in_form(request, status_code=403, next=safe_next(next),
                             error="Sign in from this site's own sign-in page (reload it and try again).")
    token = token.strip()
    try:
        scopes, digest = token_scopes(request, token)
    except InvalidToken:
        return _sign_in_form(request, status_code=401, next=safe_next(next),
                             error="That token is not known to this service.")
    if not scopes & {Scope.SUBMIT, Scope.ADMIN}:
        return _sign_in_form(request, status_code=403, next=safe_next(next),
                             error="That token cannot read: a worker token reaches the worker protocol only.")
    response = RedirectResponse(safe_next(next), status_code=303)
    # the cookie holds a new session's random id, never the token (service.pages.session)
    response.set_cookie(COOKIE, start_session(request, digest), httponly=True, samesite="strict", path="/",
                        max_age=int(request.app.state.settings.session_hours * 3600),
                        secure=request.url.scheme == "https")
    response.delete_cookie(PRESIGN_COOKIE, path=f"{ROOT}/sign-in", httponly=True, samesite="strict",
                           secure=request.url.scheme == "https")
    return response


@router.post("/sign-out")
def sign_out(request: Request, csrf: Annotated[str, Form(max_length=200)] = ""):
    """Needs the session's CSRF token too: another site must not sign anyone out."""
    signed_form(request, csrf)
    end_session(request)
    response = RedirectResponse(f"{ROOT}/sign-in", status_code=303)
    response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https")
    return response
