"""What every page shares: the router they are mounted on, the templates and their filters, the
render, the database session, the error page."""

from __future__ import annotations

import math
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from beaconlib import JobState
from service.clock import aware
from service.pages.session import (
    Viewer,
)

ROOT = "/ui"
TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parent / "templates"))
PAGE_SIZE = 25
CURVES = ("loss", "mse", "lambda", "alpha", "beacons")  # the series the run page plots
SORTS = {"id", "state", "progress", "rmse", "max_error", "num_beacons", "seed"}
router = APIRouter(prefix=ROOT, include_in_schema=False)
STATES = [s.value for s in JobState]  # a state filter's choices


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else str(value)
    return str(value)


def _when(value) -> str:
    value = aware(value)
    return "–" if value is None else value.strftime("%Y-%m-%d %H:%M:%S UTC")


# -- what a table shows -----------------------------------------------------------------------
def mean_std(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation (None with fewer than two values)."""
    if not values:
        return None, None
    mean = sum(values) / len(values)
    if len(values) < 2:
        return mean, None
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


def sweep_summary(points: list[tuple[dict, float | None]], keys: list[str]) -> list[dict]:
    """For each swept key but ``seed``, per value: the runs, and the mean ± std of their RMSE
    (over the runs that have one)."""
    out = []
    for key in keys:
        if key == "seed":
            continue
        groups: dict[str, list] = {}
        for point, rmse in points:
            groups.setdefault(cell(point.get(key)), []).append(rmse)
        for value, rmses in groups.items():
            measured = [r for r in rmses if r is not None]
            mean, std = mean_std(measured)
            out.append({"key": key, "value": value, "runs": len(rmses), "measured": len(measured),
                        "mean": mean, "std": std})
    return out


def cell(value) -> str:
    """A swept value as a table cell: a string as it is, a number in its shortest form."""
    if isinstance(value, str):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f"{value:g}"
    return repr(value)


TEMPLATES.env.filters["num"] = _fmt
TEMPLATES.env.filters["when"] = _when
TEMPLATES.env.globals.update(ROOT=ROOT, STATES=STATES, cell=cell)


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
