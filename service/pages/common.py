"""What every page shares: the router they are mounted on, the templates and their filters, the
render, the database session, the error page."""

from __future__ import annotations

import math
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from service.clock import aware
from service.pages import queries
from service.pages.session import (
    Viewer,
)

ROOT = "/ui"
TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parents[1] / "templates"))
PAGE_SIZE = 25
MAX_RESULT_BYTES = 20 * 1024 * 1024  # a result.json read for its environment section
CURVES = ("loss", "mse", "lambda", "alpha", "beacons")  # the series the run page plots
SORTS = {"id", "state", "progress", "rmse", "max_error", "num_beacons", "seed"}
router = APIRouter(prefix=ROOT, include_in_schema=False)


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else str(value)
    return str(value)


def _when(value) -> str:
    value = aware(value)
    return "–" if value is None else value.strftime("%Y-%m-%d %H:%M:%S UTC")


TEMPLATES.env.filters["num"] = _fmt
TEMPLATES.env.filters["when"] = _when
TEMPLATES.env.globals.update(ROOT=ROOT, STATES=queries.STATES, cell=queries.cell)


def render(request: Request, viewer: Viewer, template: str, status_code: int = 200, **context) -> HTMLResponse:
    return TEMPLATES.TemplateResponse(request, template, {"viewer": viewer,
                                                          "anonymous_read": request.app.state.settings.anonymous_read,
                                                          **context}, status_code=status_code)


def _db(request: Request):
    return request.app.state.db.session()



# -- errors -------------------------------------------------------------------------------------

def _error(request: Request, viewer: Viewer, status: int, detail) -> HTMLResponse:
    if isinstance(detail, list):
        detail = "; ".join(f"{'.'.join(map(str, e.get('loc', [])))}: {e.get('msg')}" for e in detail)
    return render(request, viewer, "error.html", status_code=status, status=status, detail=str(detail))
