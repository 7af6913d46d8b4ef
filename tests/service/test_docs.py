"""The API's documentation: the pages work offline (issue #17), and every operation of the
OpenAPI document has a summary, a description and the error answers it can really give.

A test cannot cut the network (the client is in-process: no request leaves it anyway), so
"offline" is checked as what a browser with no network would need: the pages reference only
URLs of the service itself, no absolute URL and no protocol-relative one, and the service
serves every script, style sheet and icon they name, with a JS/CSS/image content type and a
real file's size."""

from __future__ import annotations

import re
import shutil
from html.parser import HTMLParser

import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from service.api import API_PREFIX, misc
from service.app import AREAS
from service.auth import required_scopes
from tests.service.conftest import make_client
from tests.service.helpers import TOKENS

PAGES = ("/docs", "/redoc")


@pytest.fixture
def docs_client(sqlite_template, tmp_path):
    """The real app on a SQLite copy (the pages do not depend on the database)."""
    path = tmp_path / "beacon.db"
    shutil.copyfile(sqlite_template, path)
    with make_client(f"sqlite:///{path}", tmp_path) as client:
        yield client


class References(HTMLParser):
    """Every URL an HTML page makes the browser load: src, href, ReDoc's spec-url."""

    def __init__(self):
        super().__init__()
        self.urls: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.urls += [value for name, value in attrs if name in ("src", "href", "spec-url") and value]


def references(html: str) -> list[str]:
    parser = References()
    parser.feed(html)
    # Swagger UI's script names the document as `url: '/openapi.json'`
    return parser.urls + re.findall(r"""\burl:\s*['"]([^'"]+)['"]""", html)


@pytest.mark.parametrize("page", PAGES)
def test_the_docs_pages_reference_only_the_service_itself(docs_client, page):
    response = docs_client.get(page)  # no token: the pages are public, like /openapi.json
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/html")
    html = response.text
    assert not re.search(r"https?://", html), "an absolute URL: the page would reach another host"
    urls = references(html)
    assert any(u.endswith(".js") for u in urls) and "/openapi.json" in urls
    for url in urls:
        assert url.startswith("/") and not url.startswith("//"), url  # same host, same scheme


@pytest.mark.parametrize("page", PAGES)
def test_every_asset_the_pages_name_is_served(docs_client, page):
    for url in references(docs_client.get(page).text):
        response = docs_client.get(url)
        assert response.status_code == 200, url
        kind = response.headers["content-type"]
        if url.endswith(".js"):
            assert kind.split(";")[0] in ("text/javascript", "application/javascript"), (url, kind)
            assert len(response.content) > 100_000, url  # the real bundle (about 1 MB), not a stub
        elif url.endswith(".css"):
            assert kind.startswith("text/css") and len(response.content) > 50_000, (url, kind)
        elif url.endswith(".png"):
            assert kind == "image/png" and response.content[:4] == b"\x89PNG", url
        else:
            assert url == "/openapi.json" and response.json()["openapi"].startswith("3."), url


def test_redoc_asks_no_cdn_for_its_logo(docs_client):
    """The packaged ReDoc build loads its logo from the page's path, which the service serves."""
    script = docs_client.get("/docs/assets/redoc/redoc.standalone.js").text
    assert "cdn.redoc.ly" not in script and 'window.location.pathname+"/logo-mini.svg"' in script
    logo = docs_client.get("/redoc/logo-mini.svg")
    assert logo.status_code == 200 and logo.headers["content-type"] == "image/svg+xml"


def test_the_pages_follow_the_proxy_prefix(docs_client):
    """Behind a proxy that serves the app under a prefix (ASGI root_path), the pages name it."""
    behind = TestClient(docs_client.app, root_path="/beacon")
    swagger, redoc = behind.get("/beacon/docs").text, behind.get("/beacon/redoc").text
    assert '"/beacon/docs/assets/swagger/swagger-ui-bundle.js"' in swagger and "'/beacon/openapi.json'" in swagger
    assert '"/beacon/docs/assets/redoc/redoc.standalone.js"' in redoc and '"/beacon/openapi.json"' in redoc
    # the ASGI path includes root_path (uvicorn --root-path prepends it)
    assert behind.get("/beacon/docs/assets/swagger/swagger-ui.css").status_code == 200


# -- every operation documented ----------------------------------------------------------------

def operations(app):
    """(method, path, the OpenAPI operation, the route) of every documented operation (the
    routes as the routers hold them, whatever the app's inclusion makes of app.routes)."""
    mounted = [("", misc.health)] + [(API_PREFIX, router) for router in AREAS]
    routes = {(method, prefix + route.path_format): route for prefix, router in mounted for route in router.routes
              if isinstance(route, APIRoute) for method in route.methods}
    for path, item in app.openapi()["paths"].items():
        for method, operation in item.items():
            yield method.upper(), path, operation, routes[(method.upper(), path)]


def test_every_operation_has_a_summary_a_description_and_its_errors(docs_client):
    seen = 0
    for method, path, op, route in operations(docs_client.app):
        seen += 1
        where = f"{method} {path}"
        assert op.get("summary", "").strip(), f"{where}: no summary"
        assert len(op.get("description", "").strip()) >= 20, f"{where}: no description"
        codes = {int(code) for code in op["responses"]}
        needed = {401}  # an invalid token is refused everywhere, public routes included
        if any(True for _ in required_scopes(route.dependant)):
            needed |= {401, 403}
        if op.get("parameters") or op.get("requestBody"):
            needed |= {422}
        if op.get("requestBody"):
            needed |= {408, 413, 422}
        assert needed <= codes, f"{where}: {sorted(needed - codes)} not documented"
        for code in codes - {200, 201, 204}:
            answer = op["responses"][str(code)]
            assert answer["description"].strip(), f"{where} {code}: no description"
            assert "application/json" in answer.get("content", {}), f"{where} {code}: no body schema"
    assert seen >= 29  # the API's operations (the docs pages themselves are not in the schema)


def fill(path: str) -> str:
    return re.sub(r"\{[^}]+\}", lambda m: "x" if m.group(0) in ("{ref}", "{name}") else "1", path)


def test_the_documented_401s_are_real(docs_client):
    """No token: 401 on every route that needs a scope, not on public ones; an invalid token:
    401 everywhere (what the 401 entries of the document say)."""
    for method, path, _op, route in operations(docs_client.app):
        url = fill(path)
        needs_scope = any(True for _ in required_scopes(route.dependant))
        anonymous = docs_client.request(method, url)
        assert (anonymous.status_code == 401) == needs_scope, (method, url, anonymous.status_code)
        forged = docs_client.request(method, url, headers={"Authorization": "Bearer not-a-token"})
        assert forged.status_code == 401 and forged.headers["www-authenticate"] == "Bearer", (method, url)
    assert "not-a-token" not in TOKENS
