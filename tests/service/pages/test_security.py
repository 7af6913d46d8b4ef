"""The pages' surface over HTTP against the real app (uvicorn in a thread, migrated SQLite):
the read scope as in the API, stored text escaped, CSRF on every state change, the cookie's
flags, no token in a URL, the security headers."""

from __future__ import annotations

import re
from contextlib import contextmanager

import httpx
import pytest

from service.app import create_app
from service.pages.session import COOKIE
from service.settings import Settings
from tests.service.helpers import SUBMIT, TOKENS, sign_in_form
from tests.worker.fake_service import serving

pytestmark = pytest.mark.slow  # a real service process per test (docs/testing.md)

EVIL = '"><script>alert(1)</script><img src=x onerror=alert(2)>'
SPEC = {"name": EVIL, "preset": "smoke", "map": "map1", "channels": 4,
        "placement": {"kind": "learned"}, "inference": {"kind": "learned"}}


@pytest.fixture(params=[False, True], ids=["signed-in-only", "anonymous-read"])
def service(request, migrated_url, tmp_path):
    """The app served over HTTP on a migrated database (SQLite and PostgreSQL: sessions are
    rows), anonymous reads off or on."""
    url = migrated_url
    app = create_app(Settings(database_url=url, artifact_dir=tmp_path / "art", tokens=TOKENS,
                              anonymous_read=request.param), migrate=False)
    with serving(app) as base:
        yield base, request.param
        app.state.db.dispose()


def client(base: str) -> httpx.Client:
    return httpx.Client(base_url=base, timeout=30, follow_redirects=False)


@contextmanager
def signed_in(base: str, token: str = "sub-token"):
    with client(base) as c:
        res = sign_in_form(c, token, next="/ui/experiments")
        assert res.status_code == 303, res.text
        yield c


def csrf_of(html: str) -> str:
    return re.search(r'name="csrf" value="([0-9a-f]+)"', html).group(1)


PAGES = ["/ui/experiments", "/ui/experiments/1", "/ui/runs/1", "/ui/runs/1/history.json", "/ui/compare?run=1&run=2",
         "/ui/leaderboard", "/ui/queue", "/ui/maps", "/ui/datasets"]


def test_pages_need_the_read_scope_as_the_api_does(service):
    base, anonymous = service
    httpx.post(base + "/api/v1/experiments", json={"spec": SPEC, "sweep": {"seed": [0, 1]}}, headers=SUBMIT,
               timeout=30).raise_for_status()
    with client(base) as c:
        for path in PAGES:
            res = c.get(path)
            if anonymous:
                assert res.status_code == 200, path
            else:  # to the sign-in page, coming back here after
                assert res.status_code == 303 and res.headers["location"].startswith("/ui/sign-in?next=%2Fui%2F"), path
    with signed_in(base) as c:
        for path in PAGES:
            assert c.get(path).status_code == 200, path
    with client(base) as c:  # a worker token reads nothing: it cannot sign in
        res = sign_in_form(c, "wrk-token")
        assert res.status_code == 403 and f"{COOKIE}=" not in res.headers.get("set-cookie", "")


def test_stored_names_and_spec_strings_are_escaped(service):
    base, _ = service
    httpx.post(base + "/api/v1/experiments", json={"spec": SPEC, "sweep": {"seed": [0, 1]}}, headers=SUBMIT,
               timeout=30).raise_for_status()
    with signed_in(base) as c:
        for path in ["/ui/experiments", "/ui/experiments/1", "/ui/runs/1", "/ui/compare?run=1&run=2",
                     "/ui/experiments?q=" + httpx.QueryParams({"x": EVIL})["x"]]:
            html = c.get(path).text
            assert "<script>alert" not in html and "<img src=x" not in html, path
            assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html, path


def test_every_state_change_needs_the_sessions_csrf_token_from_this_site(service):
    base, _ = service
    res = httpx.post(base + "/api/v1/experiments", json={"spec": SPEC}, headers=SUBMIT, timeout=30)
    run_id, experiment_id = res.json()["runs"][0]["id"], res.json()["id"]
    with signed_in(base) as c:
        token = csrf_of(c.get(f"/ui/runs/{run_id}").text)
        for form in ({}, {"csrf": "0" * 64}):  # none, and a wrong one
            assert c.post(f"/ui/runs/{run_id}/cancel", data=form).status_code == 403
            assert c.post(f"/ui/experiments/{experiment_id}/cancel", data=form).status_code == 403
        # the right token from another site's page
        other = c.post(f"/ui/runs/{run_id}/cancel", data={"csrf": token}, headers={"Origin": "http://evil.example"})
        assert other.status_code == 403
        assert httpx.get(f"{base}/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "queued"
        # another session's token does not fit this one
        with signed_in(base, "adm-token") as admin:
            assert csrf_of(admin.get(f"/ui/runs/{run_id}").text) != token
        # sign-out needs it too
        assert c.post("/ui/sign-out", data={"csrf": "nope"}).status_code == 403
        done = c.post(f"/ui/runs/{run_id}/cancel", data={"csrf": token}, headers={"Origin": base})
        assert done.status_code == 303
        assert httpx.get(f"{base}/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "cancelled"
        retried = c.post(f"/ui/runs/{run_id}/retry", data={"csrf": token})
        assert retried.status_code == 303
        assert httpx.get(f"{base}/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "queued"


def test_a_reader_without_a_session_cannot_change_anything(service):
    base, anonymous = service
    res = httpx.post(base + "/api/v1/experiments", json={"spec": SPEC}, headers=SUBMIT, timeout=30)
    run_id, experiment_id = res.json()["runs"][0]["id"], res.json()["id"]
    with client(base) as c:
        if anonymous:
            page = c.get(f"/ui/experiments/{experiment_id}").text
            assert "cancel-experiment" not in page and 'name="csrf"' not in page
        for path in (
            f"/ui/runs/{run_id}/cancel",
            f"/ui/experiments/{experiment_id}/cancel",
            f"/ui/runs/{run_id}/retry",
        ):
            assert c.post(path, data={"csrf": ""}).status_code == 401
    assert httpx.get(f"{base}/api/v1/runs/{run_id}", headers=SUBMIT).json()["state"] == "queued"


def test_the_cookie_is_httponly_samesite_strict_and_no_token_is_in_a_url(service):
    base, _ = service
    with client(base) as c:
        res = sign_in_form(c, "sub-token", next="//evil.example/x")
        cookie = next(v for k, v in res.headers.multi_items() if k == "set-cookie" and v.startswith(COOKIE))
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/" in cookie
        assert res.headers["location"] == "/ui/experiments"  # never off this site
        assert "sub-token" not in res.headers["location"]
        page = c.get("/ui/experiments").text
        assert "sub-token" not in page  # never written into a page either
        # the sign-in form is a POST: a GET with the token in its query signs nobody in
        res = c.get("/ui/sign-in", params={"token": "adm-token"})
        assert f"{COOKIE}=" not in res.headers.get("set-cookie", "") and "adm-token" not in res.text
        out = c.post("/ui/sign-out", data={"csrf": csrf_of(page)})
        assert out.status_code == 303 and 'beacon_session=""' in out.headers["set-cookie"]


@pytest.mark.parametrize("anonymous", [False, True], ids=["signed-in-only", "anonymous-read"])
def test_the_cookie_is_a_session_id_not_the_token_and_sign_out_ends_it(one_service, anonymous):
    """The cookie opens nothing in the API; a copy of it reads the pages only while its
    session lasts: after sign-out the copy is a stranger; each sign-in has its own CSRF token."""
    with one_service(anonymous_read=anonymous) as base:
        _cookie_is_a_session(base, anonymous)


def _cookie_is_a_session(base: str, anonymous: bool) -> None:
    with signed_in(base) as c:
        cookie = c.cookies[COOKIE]
        assert "sub-token" not in cookie and len(cookie) >= 40
        assert httpx.get(base + "/api/v1/runs", headers={"Authorization": f"Bearer {cookie}"}).status_code == 401
        first = csrf_of(c.get("/ui/experiments").text)
        with client(base) as copy:
            copy.cookies.set(COOKIE, cookie)
            assert 'id="sign-out"' in copy.get("/ui/experiments").text  # the copy is the session, for now
            assert c.post("/ui/sign-out", data={"csrf": first}).status_code == 303
            after = copy.get("/ui/experiments")
            assert 'id="sign-out"' not in after.text
            assert after.status_code == (200 if anonymous else 303)
            assert copy.post("/ui/sign-out", data={"csrf": first}).status_code == 401  # nothing left to end
    with signed_in(base) as c, signed_in(base) as again:  # the same token, two sign-ins: two form tokens
        assert csrf_of(c.get("/ui/experiments").text) != csrf_of(again.get("/ui/experiments").text) != first


@pytest.fixture
def one_service(migrated_url, tmp_path):
    """A migrated database (SQLite or PostgreSQL) and a way to serve it with given settings
    (restarts included)."""
    url = migrated_url

    @contextmanager
    def serve(**settings):
        app = create_app(Settings(**{"database_url": url, "artifact_dir": tmp_path / "art", "tokens": TOKENS,
                                     **settings}), migrate=False)
        with serving(app) as base:
            yield base
        app.state.db.dispose()

    serve.url = url
    return serve


def _sessions(url: str, column: str | None = None, minutes_ago: float = 0.0) -> int:
    """How many sessions are stored; with ``column``, first set it to that long ago."""
    from datetime import UTC, datetime, timedelta  # noqa: PLC0415

    from sqlalchemy import create_engine, text  # noqa: PLC0415

    engine = create_engine(url)
    with engine.begin() as conn:
        if column:
            conn.execute(text(f"UPDATE web_sessions SET {column} = :t"),
                         {"t": datetime.now(UTC) - timedelta(minutes=minutes_ago)})
        count = conn.execute(text("SELECT count(*) FROM web_sessions")).scalar()
    engine.dispose()
    return count


@pytest.mark.parametrize("ending", ["idle", "expired", "token revoked"])
def test_a_session_ends_when_idle_past_its_age_or_its_token_revoked(one_service, ending):
    with one_service() as base, signed_in(base) as c:
        assert 'id="sign-out"' in c.get("/ui/experiments").text
        assert _sessions(one_service.url) == 1
        if ending == "idle":  # its last request longer ago than session_idle_minutes (60)
            _sessions(one_service.url, "last_seen_at", minutes_ago=61)
        elif ending == "expired":
            _sessions(one_service.url, "expires_at", minutes_ago=1)
        if ending != "token revoked":
            res = c.get("/ui/experiments")
            assert res.status_code == 303 and res.headers["location"].startswith("/ui/sign-in")
            assert _sessions(one_service.url) == 0  # deleted once seen over
        cookie = c.cookies[COOKIE]
    if ending == "token revoked":  # the service restarted without the token: its sessions end
        with one_service(tokens={k: v for k, v in TOKENS.items() if k != "sub-token"}) as base, client(base) as c:
            c.cookies.set(COOKIE, cookie)
            res = c.get("/ui/experiments")
            assert res.status_code == 303 and res.headers["location"].startswith("/ui/sign-in")
            assert _sessions(one_service.url) == 0


def test_pages_carry_a_strict_content_security_policy(service):
    base, _ = service
    with signed_in(base) as c:
        res = c.get("/ui/experiments")
        csp = res.headers["content-security-policy"]
        assert "script-src 'self' 'wasm-unsafe-eval'" in csp and "frame-ancestors 'none'" in csp
        assert res.headers["x-frame-options"] == "DENY"
        assert "<script>" not in res.text  # no inline script: every script is a file of this site
        # the API renders nothing: its own policy forbids everything and sandboxes a download
        assert c.get("/api/v1/maps", headers=SUBMIT).headers["content-security-policy"] == \
            "default-src 'none'; frame-ancestors 'none'; sandbox"


def test_map_upload_refusals_are_shown_at_their_fields(service):
    base, _ = service
    with signed_in(base) as c:
        token = csrf_of(c.get("/ui/maps").text)
        bad = c.post("/ui/maps", data={"csrf": token, "name": "plan", "format": "png"},
                     files={"file": ("plan.png", b"not a png", "image/png")})
        assert bad.status_code == 422 and 'id="error-scale"' in bad.text
        bad = c.post("/ui/maps", data={"csrf": token, "name": "1234", "format": "nbp"},
                     files={"file": ("plan.txt", b"x", "text/plain")})
        assert bad.status_code == 422 and 'id="error-name"' in bad.text
        svg = (b'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 500">'
               b'<rect x="0" y="0" width="1000" height="500"/></svg>')
        ok = c.post("/ui/maps", data={"csrf": token, "name": "office", "format": "svg"},
                    files={"file": ("office.svg", svg, "image/svg+xml")})
        assert ok.status_code == 201 and 'id="map-created"' in ok.text, ok.text[-2000:]
        assert httpx.get(base + "/api/v1/maps/office", headers=SUBMIT).json()["name"] == "office"
        again = c.post("/ui/maps", data={"csrf": token, "name": "office", "format": "svg"},
                       files={"file": ("office.svg", svg, "image/svg+xml")})
        assert again.status_code == 422 and 'id="error-name"' in again.text
        no_csrf = c.post(
            "/ui/maps", data={"name": "x", "format": "svg"}, files={"file": ("a.svg", svg, "image/svg+xml")}
        )
        assert no_csrf.status_code == 403


@pytest.mark.parametrize("headers", [{"Origin": "http://evil.example"}, {"Sec-Fetch-Site": "cross-site"},
                                     {"Referer": "http://evil.example/page"}])
def test_a_sign_in_from_another_site_signs_nobody_in(service, headers):
    base, _ = service
    with client(base) as c:
        res = sign_in_form(c, "sub-token", next="/ui/experiments", headers=headers)
        assert res.status_code == 403 and f"{COOKIE}=" not in res.headers.get("set-cookie", "")
        assert "this site&#39;s own sign-in page" in res.text or "this site's own sign-in page" in res.text


def test_a_sign_in_without_the_pages_own_token_signs_nobody_in(service):
    base, _ = service
    with client(base) as c:  # as another site's form would post: no pre-session cookie, a made-up token
        res = c.post("/ui/sign-in", data={"token": "sub-token", "presign": "made-up"})
        assert res.status_code == 403 and f"{COOKIE}=" not in res.headers.get("set-cookie", "")
        c.get("/ui/sign-in")  # the cookie, but a form token of its own choosing
        res = c.post("/ui/sign-in", data={"token": "sub-token", "presign": "made-up"})
        assert res.status_code == 403 and f"{COOKIE}=" not in res.headers.get("set-cookie", "")
