"""The lab in a browser: pages served by the service itself under ``/ui`` (same process, same
tokens). ``install(app)`` adds the routes, the vendored assets (``service/pages/static``: htmx and
uPlot from their npm packages, with their licences) and the Rerun web viewer's files from
the installed ``rerun-notebook`` package (the same version as ``rerun-sdk``), and renders the
service's errors on these paths as pages."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import urlencode

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from service.errors import ServiceError

# the pages by area, each registering its routes on the shared router (import order is
# registration order)
from service.pages import datasets, experiments, maps, queue, runs, sign_in  # noqa: F401
from service.pages.assets import RERUN_PACKAGE, RERUN_VIEWER_FILES, rerun_viewer_file
from service.pages.common import ROOT, render, router
from service.pages.session import NotAllowed, NotSignedIn, viewer_of

STATIC = Path(__file__).resolve().parent / "static"
# no inline script anywhere; 'wasm-unsafe-eval' lets the Rerun viewer compile its Wasm
CSP = ("default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; "
       "img-src 'self' data: blob:; connect-src 'self'; worker-src 'self' blob:; object-src 'none'; "
       "base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
HEADERS = {"Content-Security-Policy": CSP, "X-Frame-Options": "DENY", "Referrer-Policy": "same-origin",
           "X-Content-Type-Options": "nosniff"}
# /docs and /redoc: Swagger UI starts from one inline script of its own (no user content on
# these pages); ReDoc runs a worker from a blob
DOCS_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
            "img-src 'self' data:; worker-src 'self' blob:; connect-src 'self'; object-src 'none'; "
            "base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
# everything else (JSON, artifacts, pictures) renders nothing: a downloaded file that a browser
# would open as a page runs no script, and no response is framed
API_CSP = "default-src 'none'; frame-ancestors 'none'; sandbox"
DOCS_PATHS = ("/docs", "/redoc")


def security_headers(path: str) -> dict[str, str]:
    """The headers every response of ``path`` carries (``SecurityHeaders``)."""
    if path == ROOT or path.startswith(ROOT + "/"):
        return HEADERS
    csp = DOCS_CSP if any(path == p or path.startswith(p + "/") for p in DOCS_PATHS) else API_CSP
    return {**HEADERS, "Content-Security-Policy": csp}


def install(app: FastAPI) -> None:
    app.include_router(router)
    app.mount(f"{ROOT}/static", StaticFiles(directory=str(STATIC)), name="ui-static")

    @app.get(f"{ROOT}/rerun-viewer/{{name}}", include_in_schema=False)
    def rerun_viewer(name: str):
        path = rerun_viewer_file(name)
        if path is None:
            return Response(
                f"{name}: not served (is {RERUN_PACKAGE} installed?)", status_code=404, media_type="text/plain"
            )
        return FileResponse(
            path, media_type=RERUN_VIEWER_FILES[name], headers={"Cache-Control": "public, max-age=86400"}
        )

    @app.get("/", include_in_schema=False)
    def root():
        return RedirectResponse(f"{ROOT}/experiments", status_code=303)

    api_error = app.exception_handlers.get(ServiceError)

    async def service_error(request: Request, exc: ServiceError):
        if not request.url.path.startswith(ROOT + "/"):
            if api_error is None:  # an app without the API's handler: the same body, plainly
                return JSONResponse({"detail": exc.detail}, status_code=exc.status, headers=exc.headers)
            return await api_error(request, exc)
        detail = exc.detail
        if isinstance(detail, list):
            detail = "; ".join(f"{'.'.join(map(str, e.get('loc', [])))}: {e.get('msg')}" for e in detail)
        response = render(request, viewer_of(request), "error.html", status_code=exc.status, status=exc.status,
                          detail=str(detail))
        response.headers.update(exc.headers or {})  # Retry-After of a 429 or a 503
        return response

    async def not_signed_in(request: Request, exc: NotSignedIn):
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        response = RedirectResponse(f"{ROOT}/sign-in?" + urlencode({"next": target}), status_code=303)
        return response

    async def not_allowed(request: Request, exc: NotAllowed):
        return render(request, viewer_of(request), "error.html", status_code=exc.status, status=exc.status,
                      detail=exc.detail)

    api_invalid = app.exception_handlers.get(RequestValidationError)

    async def invalid_request(request: Request, exc: RequestValidationError):
        """A page's refused parameter is a page naming the field (never the API's raw JSON)."""
        if not request.url.path.startswith(ROOT + "/"):
            if api_invalid is None:
                return JSONResponse({"detail": exc.errors()}, status_code=422)
            return await api_invalid(request, exc)
        detail = "; ".join(f"{'.'.join(str(part) for part in e.get('loc', [])[1:]) or 'request'}: {e.get('msg')}"
                           for e in exc.errors())
        return render(request, viewer_of(request), "error.html", status_code=422, status=422, detail=detail)

    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(ServiceError, service_error)
    app.add_exception_handler(NotSignedIn, not_signed_in)
    app.add_exception_handler(NotAllowed, not_allowed)

    app.add_middleware(SecurityHeaders)


class SecurityHeaders:
    """Plain ASGI: the security headers (CSP, no framing, no sniffing, the referrer kept to
    this origin) on every response: the pages', the docs' (``DOCS_CSP``) and the API's,
    artifacts and pictures included (``API_CSP``); a header a route set itself is kept."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = security_headers(scope["path"])

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                present = {k.lower() for k, _ in message.get("headers", [])}
                extra = [
                    (k.lower().encode(), v.encode()) for k, v in headers.items() if k.lower().encode() not in present
                ]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        return await self.app(scope, receive, send_with_headers)
