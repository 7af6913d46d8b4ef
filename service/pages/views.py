"""The pages: server-rendered HTML (Jinja2, autoescaped) under ``/ui``, live parts refreshed
by htmx (the page fetched again and its table swapped in) and curves drawn by uPlot from
``/ui/runs/{id}/history.json``. Every route reads its caller from the sign-in cookie
(``service.pages.session``); the ones that change state are POST forms with a CSRF token.
What the API already does (cancel, retry, map uploads, the leaderboard) is called, not copied."""

from __future__ import annotations

import json
import math
import re
import secrets
from contextlib import contextmanager
from datetime import timedelta
from pathlib import Path
from typing import Annotated, Literal
from urllib.parse import urlencode

import yaml
from fastapi import APIRouter, File, Form, Query, Request, UploadFile
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from pydantic import ValidationError
from sqlalchemy import select

from beaconlib import (
    BeaconLabError,
    JobState,
    channel_colour,
    compact_spec,
    config_settings,
    map_format_of,
    protocol,
    read_survey,
)
from service import actions, crud, map_files, metric_points, sheets, surveys
from service.artifacts import listed, readable, trusted, validate_name
from service.auth import InvalidToken
from service.clock import aware
from service.errors import Conflict, Invalid, NotFound, ServiceError
from service.models import Artifact, DatasetRecord, Experiment, Job, MapRecord, Run
from service.pages import queries
from service.pages.assets import rerun_viewer_version
from service.pages.session import (
    ANONYMOUS,
    COOKIE,
    PRESIGN_COOKIE,
    PRESIGN_SECONDS,
    Viewer,
    end_session,
    presign_matches,
    reader,
    same_site_request,
    signed_form,
    start_session,
    submitter,
    token_scopes,
)
from service.params import DbId, upload_slot
from service.render import (
    THUMBNAIL_PIXELS,
    RenderError,
    error_map_top,
    image_size,
    plan_thumbnail_png,
    survey_errors,
    survey_picture,
)
from service.schemas import MAP_NAME_PATTERN, ExperimentIn
from service.settings import Scope
from service.text import first_line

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


# -- experiments --------------------------------------------------------------------------------

@router.get("/experiments", response_class=HTMLResponse)
def experiments_page(request: Request, state: Annotated[str | None, Query(max_length=20)] = None,
                     map: Annotated[str | None, Query(max_length=200)] = None,
                     kind: Annotated[str | None, Query(max_length=40)] = None,
                     q: Annotated[str | None, Query(max_length=200)] = None,
                     page: Annotated[int, Query(ge=1, le=100_000)] = 1):
    viewer = reader(request)
    state, notice = _state_filter(state)
    with _db(request) as session:
        map_id = None
        if map:
            try:
                map_id = crud.resolve_map(session, ref=map).id
            except NotFound:
                notice, map_id = f"no map named {map!r}", -1
        rows, total = queries.experiments(session, state=state, map_id=map_id, kind=kind or None, text=q or None,
                                          limit=PAGE_SIZE, offset=(page - 1) * PAGE_SIZE)
        map_names = session.scalars(select(MapRecord.name).order_by(MapRecord.name).limit(500)).all()
    filters = {k: v for k, v in {"state": state, "map": map, "kind": kind, "q": q}.items() if v}
    pages = max(1, -(-total // PAGE_SIZE))

    def link(p: int) -> str:
        return f"{ROOT}/experiments?" + urlencode({**filters, "page": p})

    return render(request, viewer, "experiments.html", rows=rows, total=total, page=page, pages=pages,
                  filters=filters, map_names=map_names, notice=notice, link=link,
                  live=any(r.counts.get("running") or r.counts.get("queued") for r in rows))


def _state_filter(given: str | None) -> tuple[JobState | None, str | None]:
    """The filter form's state: '' (its default, "any") is no filter; an unknown one is
    shown as a notice and not applied."""
    if not given:
        return None, None
    try:
        return JobState(given), None
    except ValueError:
        return None, f"no state {given!r}: one of {', '.join(JobState)}"


def _sort_key(key: str):
    def value(row):
        v = row[key]
        return (v is None, v if not isinstance(v, str) else v.lower())
    return value


PC_WIDTH, PC_HEIGHT, PC_MARGIN = 640, 240, 30  # the parallel-coordinates view, in SVG units


def _ramp(t: float) -> str:
    """A dark-blue -> green -> yellow colour for t in [0, 1] (the error maps' ramp)."""
    stops = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)]
    x = min(max(t, 0.0), 1.0) * (len(stops) - 1)
    i = min(int(x), len(stops) - 2)
    f = x - i
    r, g, b = (round(stops[i][c] * (1 - f) + stops[i + 1][c] * f) for c in range(3))
    return f"#{r:02x}{g:02x}{b:02x}"


def _axis(values: list, top: float, bottom: float):
    """An axis of the parallel coordinates: (where a value goes, its ticks): numbers on a
    linear scale (the lowest at the bottom), anything else as categories in sorted order."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        lo, span = min(values), (max(values) - min(values)) or 1.0

        def number(v):
            return bottom - (v - lo) / span * (bottom - top)

        return number, [(number(v), queries.cell(v)) for v in sorted({min(values), max(values)})]
    order = sorted({queries.cell(v) for v in values})
    gap = (bottom - top) / max(1, len(order) - 1)

    def category(v):
        return bottom - order.index(queries.cell(v)) * gap if len(order) > 1 else (top + bottom) / 2

    return category, [(category(v), v) for v in order]


def parallel_coordinates(rows: list[dict], keys: list[str]) -> dict | None:
    """A sweep's settings against its RMSE as parallel coordinates: an axis per swept key
    (numbers on a linear scale, anything else as categories in sorted order) and one for
    the RMSE, one line per succeeded run coloured by its RMSE (low: dark); None with no
    swept key or fewer than two scored runs."""
    scored = [r for r in rows if r["rmse"] is not None]
    if not keys or len(scored) < 2:
        return None
    names = [*keys, "RMSE"]
    step = (PC_WIDTH - 2 * PC_MARGIN) / max(1, len(names) - 1)
    top, bottom = PC_MARGIN, PC_HEIGHT - PC_MARGIN
    axes, position = [], {}
    for a, name in enumerate(names):
        values = [r["rmse"] if name == "RMSE" else r["point"].get(name) for r in scored]
        place, ticks = _axis(values, top, bottom)
        position[name] = place
        axes.append({"name": name, "x": PC_MARGIN + a * step, "ticks": ticks})
    lo, hi = min(r["rmse"] for r in scored), max(r["rmse"] for r in scored)
    lines = []
    for r in sorted(scored, key=lambda r: -r["rmse"]):  # the best drawn last, on top
        points = " ".join(f"{axes[a]['x']:.1f},{position[name](r['rmse'] if name == 'RMSE' else r['point'].get(name)):.1f}"
                          for a, name in enumerate(names))
        lines.append({"points": points, "colour": _ramp((r["rmse"] - lo) / ((hi - lo) or 1.0)),
                      "title": f"run {r['id']}: " + ", ".join(f"{k}={queries.cell(r['point'].get(k))}" for k in keys)
                      + f", RMSE {r['rmse']:.4g}"})
    return {"width": PC_WIDTH, "height": PC_HEIGHT, "top": top, "bottom": bottom, "axes": axes, "lines": lines,
            "low": lo, "high": hi}


MAX_CURVE_RUNS = 30  # the runs an experiment page draws the curves of (the first started)


@router.get("/experiments/{experiment_id}", response_class=HTMLResponse)
def experiment_page(request: Request, experiment_id: DbId,
                    sort: Annotated[str, Query(max_length=200)] = "id"):
    viewer = reader(request)
    with _db(request) as session:
        experiment = session.get(Experiment, experiment_id)
        if experiment is None:
            raise NotFound(f"experiment {experiment_id} not found")
        runs = queries.experiment_runs(session, experiment_id)
        keys = list((experiment.sweep or {}).keys())
        rows = [{"id": run.id, "state": str(job.state), "progress": job.progress, "rmse": run.rmse,
                 "max_error": run.max_error, "num_beacons": run.num_beacons, "seed": run.seed,
                 "method": run.method, "point": run.sweep_point or {}, "error": first_line(job.error),
                 "cancel_requested": job.cancel_requested, "cancellable": not JobState(job.state).final,
                 "retryable": JobState(job.state).retryable,
                 **{f"sweep:{k}": (run.sweep_point or {}).get(k) for k in keys}} for run, job in runs]
        summary = queries.sweep_summary([(r["point"], r["rmse"]) for r in rows], keys)
        overall = queries.mean_std([r["rmse"] for r in rows if r["rmse"] is not None])
        name, spec = experiment.name, experiment.spec
    descending = sort.startswith("-")
    field = sort.lstrip("-")
    if field in SORTS or field.removeprefix("sweep:") in keys:
        rows.sort(key=_sort_key(field), reverse=descending)
    counts = {s: sum(r["state"] == s for r in rows) for s in queries.STATES}
    started = [r for r in sorted(rows, key=lambda r: r["id"]) if r["state"] != "queued"][:MAX_CURVE_RUNS]
    curve_groups = {str(r["id"]): ", ".join(f"{k}={queries.cell(v)}" for k, v in sorted(r["point"].items()) if k != "seed")
                    or "every run" for r in started}
    return render(request, viewer, "experiment.html", experiment_id=experiment_id, name=name, spec=spec,
                  rows=rows, keys=keys, summary=summary, overall=overall, sort=sort, counts=counts,
                  curve_runs=[r["id"] for r in started], curve_groups=curve_groups, curve_limit=MAX_CURVE_RUNS,
                  parallel=parallel_coordinates(rows, keys),
                  spec_json=json.dumps(spec, indent=2, sort_keys=True),
                  live=bool(counts["running"] or counts["queued"]))


@router.post("/experiments/{experiment_id}/cancel")
def cancel_experiment(request: Request, experiment_id: DbId, csrf: Annotated[str, Form(max_length=200)] = ""):
    submitter(request, csrf)
    with _db(request) as session:
        actions.cancel_experiment(session, experiment_id)
    return RedirectResponse(f"{ROOT}/experiments/{experiment_id}", status_code=303)


MAX_RECORDING_RUNS = 100  # an experiment recording's runs (the first by id)


@router.get("/experiments/{experiment_id}/" + protocol.RECORDING_FILE)
def experiment_recording_file(request: Request, experiment_id: DbId):
    """Every run of the experiment in one Rerun recording, each under ``runs/<id>``
    (``service.pages.recording``), built from what is stored once per state of its runs
    (their jobs' states, progress and attempts, their newest metric point) and then kept
    (``app.state.recordings``): a reload streams the kept file."""
    reader(request)
    with _db(request) as session:
        experiment = session.get(Experiment, experiment_id)
        if experiment is None:
            raise NotFound(f"experiment {experiment_id} not found")
        fingerprint = queries.recording_fingerprint(session, experiment_id, MAX_RECORDING_RUNS)
    path = request.app.state.recordings.get_or_build(fingerprint, lambda: _experiment_recording(request, experiment_id))
    return FileResponse(path, media_type="application/octet-stream",
                        headers={"Content-Disposition": f'attachment; filename="experiment-{experiment_id}.rrd"',
                                 "Cache-Control": "no-store"})


def _experiment_recording(request: Request, experiment_id: int) -> bytes:
    from service.pages import recording  # rerun-sdk loads with the first recording, not at start-up

    with _db(request) as session:
        experiment = session.get(Experiment, experiment_id)
        if experiment is None:
            raise NotFound(f"experiment {experiment_id} not found")
        maps: dict[int, dict] = {}
        runs = []
        for run in session.scalars(select(Run).where(Run.experiment_id == experiment_id).order_by(Run.id)
                                   .limit(MAX_RECORDING_RUNS)):
            if run.map_id not in maps:
                record = session.get(MapRecord, run.map_id)
                maps[run.map_id] = {"width": record.width, "height": record.height, "walls": record.walls}
            runs.append({"id": run.id, "point": run.sweep_point, "placement": run.placement,
                         "error_map": run.error_map if run.kind != "survey" else None,
                         "plan": maps[run.map_id] if run.kind != "survey" else None,
                         "history": metric_points.history(session, run_id=run.id, names=list(recording.PLOTS),
                                                          max_points=1000)})
        name = experiment.name
    return recording.experiment_recording(name, runs)


@router.get("/experiments/{experiment_id}/rerun", response_class=HTMLResponse)
def experiment_rerun_page(request: Request, experiment_id: DbId):
    viewer = reader(request)
    with _db(request) as session:
        experiment = session.get(Experiment, experiment_id)
        if experiment is None:
            raise NotFound(f"experiment {experiment_id} not found")
        name = experiment.name
    return render(request, viewer, "rerun.html", title=f"Experiment {experiment_id}", name=name,
                  back=f"{ROOT}/experiments/{experiment_id}",
                  recording=f"{ROOT}/experiments/{experiment_id}/{protocol.RECORDING_FILE}", viewer_version=rerun_viewer_version())


# -- runs ---------------------------------------------------------------------------------------

def _result_doc(session, store, run_id: int) -> dict | None:
    artifact = session.scalar(select(Artifact).where(Artifact.run_id == run_id, Artifact.name == protocol.RESULT_FILE))
    if artifact is None or artifact.size > MAX_RESULT_BYTES:
        return None
    try:
        doc = json.loads(store.path(artifact.sha256).read_bytes())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(request: Request, run_id: DbId):
    viewer = reader(request)
    with _db(request) as session:
        run, job, map_name = crud.get_run(session, run_id=run_id)
        artifacts = [a for a in crud.artifacts_of(session, run_id=run_id)
                     if listed(a.name, viewer.scopes)]
        doc = _result_doc(session, request.app.state.store, run_id) if job.state == JobState.SUCCEEDED else None
        record = session.get(MapRecord, run.map_id)
        experiment_name = session.scalar(select(Experiment.name).where(Experiment.id == run.experiment_id))
        context = dict(
            run=run, job=job, state=str(job.state), map_name=map_name, experiment_name=experiment_name,
            spec_json=json.dumps(run.spec, indent=2, sort_keys=True), metrics=run.metrics or {},
            environment=(doc or {}).get("environment") or {}, artifacts=artifacts, error=first_line(job.error),
            has_error_map=run.error_map is not None, has_recording=any(a.name == protocol.RECORDING_FILE for a in artifacts),
            placements=f"{ROOT}/runs/{run_id}/files/{protocol.PLACEMENTS_FILE}" if any(a.name == protocol.PLACEMENTS_FILE for a in artifacts)
            else None, channel_colours=json.dumps({c: _hex(c) for c in range(max(run.channels, 1))}),
            plan=_plan_svg(record, (run.placement or {}).get("beacons", [])) if record else None,
            worker=job.lease_owner if trusted(viewer.scopes) else None,
            live=not JobState(job.state).final, curves=CURVES,
            can_cancel=viewer.can_submit and not JobState(job.state).final,
            can_retry=viewer.can_submit and JobState(job.state).retryable,
            report=placement_view(doc, run.metrics or {}),
            # the temperature and lambda are a learned placement's: a fixed layout has neither
            learned_placement=((run.spec or {}).get("placement") or {}).get("kind") == "learned",
        )
    return render(request, viewer, "run.html", **context)


def _hex(channel: int) -> str:
    r, g, b = channel_colour(channel)
    return f"#{r:02x}{g:02x}{b:02x}"


MAX_SVG_WALLS = 2000  # walls a page draws as SVG lines (10,000 made a 1 MB page); more: the plan's picture


def _plan_svg(record: MapRecord, beacons: list) -> dict:
    """What the SVG floor plan of a template draws: view box, walls, beacons with colours."""
    drawn = []
    for b in beacons or []:
        try:
            drawn.append({"x": float(b["x"]), "y": record.height - float(b["y"]), "channel": int(b["channel"]),
                          "colour": _hex(int(b["channel"]))})
        except (KeyError, TypeError, ValueError):
            continue
    walls, picture = [], None
    if len(record.walls or []) > MAX_SVG_WALLS:  # a page embeds at most this many: the rest is a picture
        picture, record_walls = f"{ROOT}/maps/{record.id}/plan.png?size=large", []
    else:
        record_walls = record.walls or []
    for w in record_walls:
        try:
            x1, y1, x2, y2 = (float(v) for v in w)
        except (TypeError, ValueError):
            continue
        walls.append((x1, record.height - y1, x2, record.height - y2))
    size = max(record.width, record.height) or 1.0
    channels = sorted({b["channel"] for b in drawn})
    return {"width": record.width, "height": record.height, "walls": walls, "beacons": drawn, "picture": picture,
            "stroke": size / 250, "radius": size / 80,
            "legend": [(c, _hex(c)) for c in channels]}


@router.get("/runs/{run_id}/history.json")
def run_history(request: Request, run_id: DbId):
    """The run's state and curves, for the page's plots (polled while it runs)."""
    reader(request)
    with _db(request) as session:
        run, job, _ = crud.get_run(session, run_id=run_id)
        series = metric_points.history(session, run_id=run_id, names=list(CURVES), max_points=2000)
        return JSONResponse({"id": run.id, "state": str(job.state), "progress": job.progress,
                             "final": JobState(job.state).final, "series": series},
                            headers={"Cache-Control": "no-store"})


@router.get("/runs/{run_id}/install-sheet.{ext}")
def run_install_sheet(request: Request, run_id: DbId, ext: str):
    """The run's install sheet: ``.csv`` (the list to mount) or ``.png`` (the plan with
    numbered markers, legend and scale bar)."""
    reader(request)
    if ext not in ("csv", "png"):
        raise NotFound("an install sheet is install-sheet.csv or install-sheet.png")
    with _db(request) as session:
        sheet = sheets.install_sheet(session, request.app.state.store, request.app.state.pictures, run_id, ext)
    disposition = {"Content-Disposition": f'attachment; filename="{sheet.filename}"'} if ext == "csv" else {}
    return Response(sheet.body, media_type=sheet.media_type, headers=disposition)


def placement_view(doc: dict | None, metrics: dict) -> dict | None:
    """What the run page shows of a placement: the bound against chance, an optimized
    placement's front (as a table and an SVG plot) and each beacon failed in turn."""
    if not doc or not doc.get("placement"):
        return None
    design, failures = doc.get("design") or None, doc.get("failures") or None
    front = []
    if design and isinstance(design.get("front"), dict):
        f = design["front"]
        front = [{"beacons": k, "objective": v} for k, v in zip(f.get("beacons", []), f.get("objective", []),
                                                                     strict=False)]
    scored = []
    if design and isinstance(design.get("scored"), dict):
        sc = design["scored"]
        scored = [dict(zip(sc, row, strict=False)) for row in zip(*sc.values(), strict=False)]
    rows = []
    if failures:
        rmse, bound, sets = failures.get("rmse") or [], failures.get("bound") or [], failures.get("sets") or []
        for i in range(max(len(rmse), len(bound))):
            label = " + ".join(str(j + 1) for j in sets[i]) if i < len(sets) else str(i + 1)
            rows.append({"number": label, "rmse": rmse[i] if i < len(rmse) else None,
                         "bound": bound[i] if i < len(bound) else None})
    worst = max((r["rmse"] for r in rows if r["rmse"] is not None), default=None)
    return {"design": design, "front": front, "front_svg": _front_svg(front), "scored": scored,
            "failures": rows, "worst": worst, "none_rmse": (failures or {}).get("none_rmse"),
            "failed_at_once": (failures or {}).get("k") or 1,
            "bound": metrics.get("crlb_bound"), "chance": metrics.get("chance_rmse"), "rmse": metrics.get("rmse")}


def _front_svg(front: list[dict]) -> dict | None:
    """Points of the count-against-bound plot (x: beacons, y: the bound), in a 0..1 box."""
    points = [(r["beacons"], r["objective"]) for r in front if isinstance(r.get("objective"), (int, float))]
    if len(points) < 2:
        return None
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    x0, x1, y1 = min(xs), max(xs), max(ys)
    span = (x1 - x0) or 1
    return {"points": " ".join(f"{(x - x0) / span * 300 + 40:.1f},{170 - y / (y1 or 1) * 150:.1f}" for x, y in points),
            "x0": x0, "x1": x1, "y1": y1}


@router.get("/runs/{run_id}/error-map.png")
def run_error_map(request: Request, run_id: DbId,
                  hi: Annotated[float | None, Query(gt=0, allow_inf_nan=False)] = None):
    """The error map over the floor plan (colour bar with its unit, channel legend, length
    scale); ``hi``: a comparison's shared colour scale top."""
    reader(request)
    with _db(request) as session:
        png = sheets.error_map_picture(session, request.app.state.store, request.app.state.pictures, run_id, hi)
    return Response(png, media_type="image/png")


@router.get("/runs/{run_id}/files/{name}")
def run_file(request: Request, run_id: DbId, name: str):
    """A file of the run, with the page's credentials (the Rerun viewer loads the recording
    from here); private files need an admin token as in the API."""
    viewer = reader(request)
    validate_name(name)
    if (why := readable(name, viewer.scopes)) is not None:
        return _error(request, viewer, 403, why)
    with _db(request) as session:
        artifact = session.scalar(select(Artifact).where(Artifact.run_id == run_id, Artifact.name == name))
        if artifact is None:
            raise NotFound(f"run {run_id} has no file {name!r}")
        path, content_type = request.app.state.store.path(artifact.sha256), artifact.content_type
    return FileResponse(path, media_type=content_type, filename=name)


@router.post("/runs/{run_id}/cancel")
def cancel_run(request: Request, run_id: DbId, csrf: Annotated[str, Form(max_length=200)] = ""):
    submitter(request, csrf)
    with _db(request) as session:
        actions.cancel_run(session, run_id)
    return RedirectResponse(_back(request, f"{ROOT}/runs/{run_id}"), status_code=303)


@router.post("/runs/{run_id}/retry")
def retry_run(request: Request, run_id: DbId, csrf: Annotated[str, Form(max_length=200)] = ""):
    submitter(request, csrf)
    with _db(request) as session:
        actions.retry_run(session, run_id)
    return RedirectResponse(_back(request, f"{ROOT}/runs/{run_id}"), status_code=303)


def _back(request: Request, default: str) -> str:
    referer = request.headers.get("referer", "")
    host = request.headers.get("host", "")
    rest = referer.split("://", 1)[-1]
    if rest.startswith(host + ROOT + "/"):
        return safe_next(rest[len(host):])
    return default


@router.get("/runs/{run_id}/rerun", response_class=HTMLResponse)
def rerun_page(request: Request, run_id: DbId):
    viewer = reader(request)
    with _db(request) as session:
        run, _job, _ = crud.get_run(session, run_id=run_id)
        has = session.scalar(select(Artifact.id).where(Artifact.run_id == run_id, Artifact.name == protocol.RECORDING_FILE))
        if has is None:
            raise NotFound(f"run {run_id} has no recording (yet)")
    return render(request, viewer, "rerun.html", title=f"Run {run_id}", name=run.spec.get("name") if run.spec else "",
                  back=f"{ROOT}/runs/{run_id}",
                  recording=f"{ROOT}/runs/{run_id}/files/{protocol.RECORDING_FILE}", viewer_version=rerun_viewer_version())


# -- compare ------------------------------------------------------------------------------------

@router.get("/compare", response_class=HTMLResponse)
def compare_page(request: Request, run: Annotated[list[int] | None, Query(max_length=10)] = None):
    viewer = reader(request)
    ids = list(dict.fromkeys(run or []))
    if not 2 <= len(ids) <= 10:
        return render(request, viewer, "compare.html", runs=[], ids=ids, hi=None,
                      notice="Pick 2 to 10 runs (tick their boxes on an experiment's page) to compare them.")
    items = []
    with _db(request) as session:
        for rid in ids:
            r, job, map_name = crud.get_run(session, run_id=rid)
            top = None
            if r.error_map is not None and r.kind != "survey":
                try:
                    top = error_map_top(r.error_map)
                except RenderError:
                    top = None
            items.append({"id": r.id, "name": (r.spec or {}).get("name", ""), "state": str(job.state),
                          "map": map_name, "method": r.method, "seed": r.seed, "point": r.sweep_point or {},
                          "metrics": {k: v for k, v in (r.metrics or {}).items() if isinstance(v, int | float)},
                          "has_error_map": r.error_map is not None, "top": top, "experiment_id": r.experiment_id,
                          "has_placement": bool((r.placement or {}).get("beacons"))})
            items[-1]["settings"] = {**config_settings(r.spec or {}), "seed": r.seed}
    tops = [i["top"] for i in items if i["top"] is not None]
    names = sorted({k for i in items for k in i["metrics"]})
    differences = spec_differences([i["settings"] for i in items])
    return render(request, viewer, "compare.html", runs=items, ids=ids, hi=max(tops) if tops else None,
                  metric_names=names, notice=None, differences=differences,
                  groups=configuration_labels([i["id"] for i in items], differences))


def configuration_labels(ids: list[int], differences: list[tuple[str, list]]) -> dict[str, str]:
    """Each run's configuration as a label (what sets it apart from the others, its seed
    aside): runs with one label are one configuration, drawn as one mean ± std band."""
    keys = [(k, values) for k, values in differences if k != "seed"]
    return {str(rid): ", ".join(f"{k}={queries.cell(values[i])}" for k, values in keys) or "same configuration"
            for i, rid in enumerate(ids)}


def spec_differences(settings: list[dict]) -> list[tuple[str, list]]:
    """The settings whose values differ between the runs (seed included: it is what a sweep
    of seeds changes), each with every run's value (None where a run has no such setting)."""
    keys = sorted({k for one in settings for k in one})
    rows = []
    for key in keys:
        values = [one.get(key) for one in settings]
        if any(v != values[0] for v in values[1:]):
            rows.append((key, values))
    return rows


# -- new experiments ----------------------------------------------------------------------------

MAX_SPEC_CHARS = 200_000  # the form's spec and sweep, each (the API's body limit is larger)
SPEC_HELP = "JSON or YAML: the experiment spec, as `beacon-worker submit` takes it"


def _parsed(text: str, field: str, errors: dict) -> object:
    """A form field's JSON or YAML (JSON is YAML); a parse error is kept at the field."""
    if not text.strip():
        return None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        errors[field] = f"not JSON or YAML{where}: {getattr(exc, 'problem', None) or exc}"
        return None


def _new_form(request, viewer, *, status_code=200, spec_text="", sweep_text="", priority=0, errors=None,
              from_run=None):
    return render(request, viewer, "new.html", status_code=status_code, spec_text=spec_text, sweep_text=sweep_text,
                  priority=priority, errors=errors or {}, from_run=from_run, help=SPEC_HELP)


@router.get("/new", response_class=HTMLResponse)
def new_experiment_page(request: Request, from_run: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None):
    """The spec form; ``from_run``: prefilled with that run's spec as a person would write it
    (its preset and what it sets apart from it: "run again with changes")."""
    viewer = reader(request)
    spec_text = json.dumps({"preset": "smoke", "map": "map1", "channels": 4, "placement": {"kind": "learned"}},
                           indent=2)
    if from_run is not None:
        with _db(request) as session:
            run, _job, _name = crud.get_run(session, run_id=from_run)
            spec_text = json.dumps(compact_spec(run.spec or {}), indent=2)
    return _new_form(request, viewer, spec_text=spec_text, from_run=from_run)


@router.post("/new", response_class=HTMLResponse)
def new_experiment(request: Request, csrf: Annotated[str, Form(max_length=200)] = "",
                   spec: Annotated[str, Form(max_length=MAX_SPEC_CHARS)] = "",
                   sweep: Annotated[str, Form(max_length=MAX_SPEC_CHARS)] = "",
                   priority: Annotated[str, Form(max_length=20)] = "0"):
    """Queue an experiment from the form, as ``POST /api/v1/experiments`` does (the same
    checks, the same 422s, each shown at its field with the form as it was sent)."""
    viewer = submitter(request, csrf)
    errors: dict[str, str] = {}
    body: dict = {"spec": _parsed(spec, "spec", errors), "sweep": _parsed(sweep, "sweep", errors)}
    if "spec" not in errors and not isinstance(body["spec"], dict):
        errors["spec"] = "give the spec as a mapping of settings, e.g. {\"preset\": \"smoke\"}"
    if body["sweep"] is None:
        body.pop("sweep")
    try:
        body["priority"] = int(priority or 0)
    except ValueError:
        errors["priority"] = "an integer from -1000 to 1000"
    if not errors:
        try:
            checked = ExperimentIn.model_validate(body).model_dump(mode="json")
            with _db(request) as session:
                experiment, _ = crud.submit_experiment(session, body=checked, idempotency_key=None,
                                                       max_attempts=request.app.state.settings.max_attempts)
                experiment_id = experiment.id
            return RedirectResponse(f"{ROOT}/experiments/{experiment_id}", status_code=303)
        except ValidationError as exc:
            for e in exc.errors():
                errors[".".join(str(p) for p in e["loc"])] = e["msg"]
        except Invalid as exc:
            for e in exc.detail if isinstance(exc.detail, list) else [{"loc": ["body"], "msg": str(exc.detail)}]:
                loc = [str(p) for p in e.get("loc", [])]
                errors[".".join(loc[1:] if loc[:1] == ["body"] else loc) or "spec"] = str(e.get("msg"))
    return _new_form(request, viewer, status_code=422, spec_text=spec, sweep_text=sweep, priority=priority,
                     errors=errors)


# -- leaderboard, queue, maps, datasets ---------------------------------------------------------

@router.get("/leaderboard", response_class=HTMLResponse)
def leaderboard_page(request: Request, map: Annotated[str | None, Query(max_length=200)] = None):
    viewer = reader(request)
    with _db(request) as session:
        try:
            rows, notice = request.app.state.leaderboard.rows(session, map or None), None
        except NotFound:
            rows, notice = [], f"no map named {map!r}"
    return render(request, viewer, "leaderboard.html", rows=rows, map=map, notice=notice)




@router.get("/queue", response_class=HTMLResponse)
def queue_page(request: Request):
    viewer = reader(request)
    lease = timedelta(seconds=request.app.state.settings.lease_seconds)
    with _db(request) as session:
        counts = queries.queue_counts(session)
        running = [{"job": j.id, "run": rid, "experiment": eid, "name": name, "map": map_name,
                    "progress": j.progress, "worker": j.lease_owner if trusted(viewer.scopes) else None,
                    "heartbeat": aware(j.lease_expires_at) - lease if j.lease_expires_at else None,
                    "started": j.started_at, "attempts": j.attempts}
                   for j, rid, eid, name, map_name in queries.running_jobs(session)]
        queued = [{"job": j.id, "run": rid, "experiment": eid, "name": name, "priority": j.priority}
                  for j, rid, eid, name in queries.queued_next(session)]
    return render(request, viewer, "queue.html", counts=counts, running=running, queued=queued, live=True)


@router.get("/maps", response_class=HTMLResponse)
def maps_page(request: Request, page: Annotated[int, Query(ge=1, le=100_000)] = 1):
    viewer = reader(request)
    return _maps(request, viewer, page, errors={}, values={}, status_code=200, created=None)


def _maps(request, viewer, page, *, errors, values, status_code, created):
    with _db(request) as session:
        records, total = queries.maps(session, limit=PAGE_SIZE, offset=(page - 1) * PAGE_SIZE)
        items = [{"id": r.id, "name": r.name, "width": r.width, "height": r.height, "builtin": r.builtin,
                  "walls": r.walls, "sites": r.sites, "size": image_size(r.width, r.height, THUMBNAIL_PIXELS)}
                 for r in records]
    return render(request, viewer, "maps.html", status_code=status_code, maps=items, total=total, page=page,
                  pages=max(1, -(-total // PAGE_SIZE)), errors=errors, values=values, created=created,
                  formats=["auto", "nbp", "svg", "dxf", "png", "occ"])


PLAN_PIXELS = {"small": THUMBNAIL_PIXELS, "large": 800}  # the two sizes a plan's picture is drawn at


@router.get("/maps/{map_id}/plan.png")
def map_plan_picture(request: Request, map_id: DbId, size: Literal["small", "large"] = "small"):
    """A floor plan's walls as a picture (the maps page's thumbnails; a run page's plan
    where the map has more walls than a page embeds), drawn once per map and size (ids are
    never reused); a deleted map's is gone at once."""
    reader(request)
    pictures = request.app.state.pictures
    key = ("plan", map_id, PLAN_PIXELS[size])
    with _db(request) as session:
        if session.scalar(select(MapRecord.id).where(MapRecord.id == map_id)) is None:
            raise NotFound(f"map {map_id} not found")
        png = pictures.get(key)
        if png is None:
            record = session.get(MapRecord, map_id)
            try:
                png = plan_thumbnail_png(record.width, record.height, record.walls, pixels=PLAN_PIXELS[size])
            except RenderError as exc:
                raise Conflict(f"map {map_id}: {exc}") from None
            pictures.put(key, png)
    return Response(png, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})


UPLOAD_FIELDS = ("name", "format", "scale", "file")


@router.post("/maps", response_class=HTMLResponse)
def upload_map(request: Request, file: Annotated[UploadFile, File()],
               name: Annotated[str, Form(max_length=200)] = "", format: Annotated[str, Form(max_length=10)] = "auto",
               scale: Annotated[str, Form(max_length=50)] = "", csrf: Annotated[str, Form(max_length=200)] = ""):
    """A map file from a form, read as the API's upload reads it (``service.map_files``: the
    format from the file's name by default); each refusal is shown at its field."""
    viewer = submitter(request, csrf)
    values = {"name": name, "format": format, "scale": scale}
    errors: dict[str, str] = {}
    if format == "auto":  # from the file's name, as the CLI does
        found = map_format_of(file.filename)
        if found not in map_files.OPTIONS:
            errors["format"] = (f"no map format for the file {file.filename or '(no name)'!r}: choose one "
                                f"({', '.join(map_files.OPTIONS)})")
        format = found or format
    elif format not in map_files.OPTIONS:
        errors["format"] = f"auto or one of {', '.join(map_files.OPTIONS)}"
    try:
        scale_value = float(scale) if scale.strip() else None
        if scale_value is not None and not (math.isfinite(scale_value) and scale_value > 0):
            raise ValueError
    except ValueError:
        errors["scale"], scale_value = "a positive number (map units per drawing unit or pixel)", None
    if not re.fullmatch(MAP_NAME_PATTERN, name):
        errors["name"] = "letters, digits, '.', '_' or '-', starting with a letter or digit, not all digits"
    if not errors:
        try:
            # the API's upload: the file read with no transaction open, the map committed after
            with contextmanager(upload_slot)(request):  # the API's cap on uploads read at once
                plan = map_files.read_map_file(file, name, format, {"scale": scale_value},
                                               request.app.state.settings.limits)
            with _db(request) as session:  # committed before the page answers
                created = crud.create_map(session, plan=plan).name
            return _maps(request, viewer, 1, errors={}, values={}, status_code=201, created=created)
        except Invalid as exc:
            for entry in exc.errors:
                loc = [str(p) for p in entry.get("loc", [])]
                where = next((p for p in loc if p in UPLOAD_FIELDS), "file")
                errors[where] = entry.get("msg", "refused") + (
                    f" (at {'.'.join(loc[2:])})" if where == "file" and len(loc) > 2 else "")
        except ServiceError as exc:
            errors["name" if exc.status == 409 else "file"] = str(exc.detail)
    return _maps(request, viewer, 1, errors=errors, values=values, status_code=422, created=None)


@router.get("/datasets", response_class=HTMLResponse)
def datasets_page(request: Request, page: Annotated[int, Query(ge=1, le=100_000)] = 1):
    viewer = reader(request)
    with _db(request) as session:
        # by id, as the API lists them and as the maps page lists maps
        records, total = surveys.list_datasets(session, limit=PAGE_SIZE, offset=(page - 1) * PAGE_SIZE)
        scored = surveys.scored_by(session, dataset_ids=[r.id for r in records])
        items = [{"id": r.id, "name": r.name, "format": r.format, "transmitters": r.transmitters, "points": r.points,
                  "groups": r.groups, "heard": r.heard_fraction, "scored_by": scored.get(r.id),
                  "box": (r.x_min, r.y_min, r.x_max, r.y_max), "created": getattr(r, "created_at", None)}
                 for r in records]
    return render(request, viewer, "datasets.html", datasets=items, total=total, page=page,
                  pages=max(1, -(-total // PAGE_SIZE)))


@router.get("/datasets/{dataset_id}/picture.png")
def dataset_picture(request: Request, dataset_id: DbId):
    """A dataset on its plan: the transmitters, and the points coloured by the error of its
    latest succeeded survey run (its test points; the others grey beneath), on that run's
    floor plan; without such a run, the points grey on a frame of their extent. Drawn by
    ``service.render.survey_picture`` once per dataset and run, then cached."""
    reader(request)
    store, pictures = request.app.state.store, request.app.state.pictures
    with _db(request) as session:
        record = session.get(DatasetRecord, dataset_id)
        if record is None:
            raise NotFound(f"dataset {dataset_id} not found")
        run_id = surveys.scored_by(session, dataset_ids=[dataset_id]).get(dataset_id)
        run = session.execute(select(Run.map_id, Job.finished_at).join(Job, Job.run_id == Run.id)
                              .where(Run.id == run_id)).first() if run_id else None
        # what is drawn, not only the id: SQLite gives a deleted dataset's id to the next one
        key = ("dataset", dataset_id, record.name, record.points_sha256, record.transmitters_sha256, run_id,
               str(run.finished_at) if run else None)
        png = pictures.get(key)
        if png is not None:
            return Response(png, media_type="image/png")
        try:
            section = sheets.result_section(session, store, run_id, "survey") if run else None
        except RenderError:
            section = None
        plan = session.get(MapRecord, run.map_id) if section else None
        width, height = (plan.width, plan.height) if plan else surveys.frame_size(record)
        walls = plan.walls if plan else []
        files = store.path(record.points_sha256), store.path(record.transmitters_sha256)
        title = f"{record.name}: {record.points} points, {record.transmitters} transmitters"
    try:
        survey = read_survey(*files, limits=request.app.state.settings.limits)
        try:
            scored = survey_errors(section) if section else None
        except RenderError:  # a result without the errors to draw: the points grey, as unscored
            scored = None
        if scored:
            method, points, errors, _ = scored
            png = survey_picture(width, height, walls, survey.transmitter_xy, points, errors=errors, method=method,
                                 others=survey.xy, title=f"{title}; errors of run {run_id}")
        else:
            png = survey_picture(width, height, walls, survey.transmitter_xy, survey.xy,
                                 title=f"{title}; no survey run has scored it yet")
    except RenderError as exc:
        raise Conflict(f"dataset {dataset_id} cannot be drawn: {exc}") from None
    except (BeaconLabError, OSError):  # the message would name the store's files
        raise Conflict(f"dataset {dataset_id} cannot be drawn: its stored files cannot be read") from None
    pictures.put(key, png)
    return Response(png, media_type="image/png")


# -- errors -------------------------------------------------------------------------------------

def _error(request: Request, viewer: Viewer, status: int, detail) -> HTMLResponse:
    if isinstance(detail, list):
        detail = "; ".join(f"{'.'.join(map(str, e.get('loc', [])))}: {e.get('msg')}" for e in detail)
    return render(request, viewer, "error.html", status_code=status, status=status, detail=str(detail))
