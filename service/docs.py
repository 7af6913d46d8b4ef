"""The API's documentation pages, usable offline: Swagger UI at ``/docs``, ReDoc at ``/redoc``,
their scripts, styles and icons served by the service itself from the installed
``fastapi-standalone-docs`` package (``ASSETS``), never from a CDN. FastAPI's own pages load
them from a CDN (and ReDoc's fonts from Google), so they are switched off
(``FastAPI(docs_url=None, redoc_url=None)``) and these take their place, as FastAPI's "Custom
Docs UI Static Assets (Self-Hosting)" describes.

Like ``/openapi.json`` the pages and their assets are public: they are GET requests outside
``/api/``, which ``service.auth.Authenticate`` lets through (it refuses writes and bad tokens
only; the API's routes check scopes themselves)."""

from __future__ import annotations

from pathlib import Path

import fastapi_standalone_docs
from fastapi import FastAPI, Request
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

# the package's files: swagger/ (swagger-ui-dist's bundle, CSS and Apache-2.0 LICENSE),
# redoc/ (redoc.standalone.js, its licence notices, the logo it shows), fastapi/ (favicon)
ASSETS = Path(fastapi_standalone_docs.__file__).parent / "static"
ASSETS_URL = "/docs/assets"
DOCS_URL, REDOC_URL, OAUTH2_REDIRECT_URL = "/docs", "/redoc", "/docs/oauth2-redirect"


def add_docs(app: FastAPI) -> None:
    """Mount the assets and add the two pages (and Swagger UI's OAuth2 redirect page, which
    FastAPI's default docs serve too) to ``app``, made with ``docs_url=None, redoc_url=None``."""
    app.mount(ASSETS_URL, StaticFiles(directory=ASSETS), name="docs-assets")

    @app.get(DOCS_URL, include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = _root(request)
        return get_swagger_ui_html(
            openapi_url=root + app.openapi_url, title=f"{app.title} - Swagger UI",
            oauth2_redirect_url=root + OAUTH2_REDIRECT_URL,
            swagger_js_url=f"{root}{ASSETS_URL}/swagger/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{ASSETS_URL}/swagger/swagger-ui.css",
            swagger_favicon_url=f"{root}{ASSETS_URL}/fastapi/favicon.png",
            # no badge from the online validator (swagger.io would be asked about the document)
            swagger_ui_parameters={"validatorUrl": None, **(app.swagger_ui_parameters or {})},
        )

    @app.get(OAUTH2_REDIRECT_URL, include_in_schema=False)
    async def swagger_ui_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get(REDOC_URL, include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        root = _root(request)
        return get_redoc_html(
            openapi_url=root + app.openapi_url, title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{ASSETS_URL}/redoc/redoc.standalone.js",
            redoc_favicon_url=f"{root}{ASSETS_URL}/fastapi/favicon.png",
            with_google_fonts=False,  # the page's own fonts, not Google's
        )

    # the package's ReDoc build asks for its logo at the page's path + "/logo-mini.svg"
    # (instead of Redocly's CDN)
    @app.get(f"{REDOC_URL}/logo-mini.svg", include_in_schema=False)
    async def redoc_logo() -> FileResponse:
        return FileResponse(ASSETS / "redoc" / "logo-mini.svg", media_type="image/svg+xml")


def _root(request: Request) -> str:
    """The prefix a proxy serves the app under (ASGI ``root_path``), as FastAPI's pages use."""
    return request.scope.get("root_path", "").rstrip("/")
