"""The experiments: the list, one experiment (its runs, curves by configuration, parallel
coordinates), its cancel and recording, and the New page (a spec form, "run again with
changes")."""

from __future__ import annotations

import json
from typing import Annotated
from urllib.parse import urlencode

import yaml
from fastapi import Form, Query, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse
from pydantic import ValidationError

from beaconlib import (
    JobState,
    compact_spec,
    protocol,
)
from service import actions, metric_points, queries, submission
from service.errors import Invalid, NotFound
from service.pages.assets import rerun_viewer_version
from service.pages.common import (
    PAGE_SIZE,
    ROOT,
    SORTS,
    STATES,
    _db,
    cell,
    mean_std,
    render,
    router,
    sweep_summary,
)
from service.pages.session import (
    reader,
    submitter,
)
from service.params import DbId
from service.schemas import ExperimentIn
from service.text import first_line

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
                map_id = queries.maps.resolve(session, ref=map).id
            except NotFound:
                notice, map_id = f"no map named {map!r}", -1
        rows, total = queries.experiments.page(session, state=state, map_id=map_id, kind=kind or None, text=q or None,
                                          limit=PAGE_SIZE, offset=(page - 1) * PAGE_SIZE)
        map_names = queries.maps.names(session)
    filters = {k: v for k, v in {"state": state, "map": map, "kind": kind, "q": q}.items() if v}
    pages = max(1, -(-total // PAGE_SIZE))

    def link(p: int) -> str:
        return f"{ROOT}/experiments?" + urlencode({**filters, "page": p})

    return render(request, viewer, "experiments.html", rows=rows, total=total, page=page, pages=pages,
                  filters=filters, map_names=map_names, notice=notice, link=link,
                  live=any(r.counts.get(JobState.RUNNING) or r.counts.get(JobState.QUEUED) for r in rows))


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

        return number, [(number(v), cell(v)) for v in sorted({min(values), max(values)})]
    order = sorted({cell(v) for v in values})
    gap = (bottom - top) / max(1, len(order) - 1)

    def category(v):
        return bottom - order.index(cell(v)) * gap if len(order) > 1 else (top + bottom) / 2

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
        points = " ".join(
            f"{axes[a]['x']:.1f},{position[name](r['rmse'] if name == 'RMSE' else r['point'].get(name)):.1f}"
            for a, name in enumerate(names)
        )
        lines.append({"points": points, "colour": _ramp((r["rmse"] - lo) / ((hi - lo) or 1.0)),
                      "title": f"run {r['id']}: " + ", ".join(f"{k}={cell(r['point'].get(k))}" for k in keys)
                      + f", RMSE {r['rmse']:.4g}"})
    return {"width": PC_WIDTH, "height": PC_HEIGHT, "top": top, "bottom": bottom, "axes": axes, "lines": lines,
            "low": lo, "high": hi}


MAX_CURVE_RUNS = 30  # the runs an experiment page draws the curves of (the first started)


@router.get("/experiments/{experiment_id}", response_class=HTMLResponse)
def experiment_page(request: Request, experiment_id: DbId,
                    sort: Annotated[str, Query(max_length=200)] = "id"):
    viewer = reader(request)
    with _db(request) as session:
        experiment = queries.experiments.get(session, experiment_id=experiment_id)
        runs = queries.experiments.runs_of(session, experiment_id=experiment_id)
        keys = list((experiment.sweep or {}).keys())
        rows = [{"id": run.id, "state": str(job.state), "progress": job.progress, "rmse": run.rmse,
                 "max_error": run.max_error, "num_beacons": run.num_beacons, "seed": run.seed,
                 "method": run.method, "point": run.sweep_point or {}, "error": first_line(job.error),
                 "cancel_requested": job.cancel_requested, "cancellable": not JobState(job.state).final,
                 "retryable": JobState(job.state).retryable,
                 **{f"sweep:{k}": (run.sweep_point or {}).get(k) for k in keys}} for run, job in runs]
        summary = sweep_summary([(r["point"], r["rmse"]) for r in rows], keys)
        overall = mean_std([r["rmse"] for r in rows if r["rmse"] is not None])
        name, spec = experiment.name, experiment.spec
    descending = sort.startswith("-")
    field = sort.lstrip("-")
    if field in SORTS or field.removeprefix("sweep:") in keys:
        rows.sort(key=_sort_key(field), reverse=descending)
    counts = {s: sum(r["state"] == s for r in rows) for s in STATES}
    started = [r for r in sorted(rows, key=lambda r: r["id"]) if r["state"] != JobState.QUEUED][:MAX_CURVE_RUNS]
    curve_groups = {str(r["id"]): ", ".join(f"{k}={cell(v)}" for k, v in sorted(r["point"].items()) if k != "seed")
                    or "every run" for r in started}
    return render(request, viewer, "experiment.html", experiment_id=experiment_id, name=name, spec=spec,
                  rows=rows, keys=keys, summary=summary, overall=overall, sort=sort, counts=counts,
                  curve_runs=[r["id"] for r in started], curve_groups=curve_groups, curve_limit=MAX_CURVE_RUNS,
                  parallel=parallel_coordinates(rows, keys),
                  spec_json=json.dumps(spec, indent=2, sort_keys=True),
                  live=bool(counts[JobState.RUNNING] or counts[JobState.QUEUED]))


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
        queries.experiments.get(session, experiment_id=experiment_id)
        fingerprint = queries.experiments.recording_fingerprint(session, experiment_id=experiment_id,
                                                                max_runs=MAX_RECORDING_RUNS)
    path = request.app.state.recordings.get_or_build(fingerprint, lambda: _experiment_recording(request, experiment_id))
    return FileResponse(path, media_type="application/octet-stream",
                        headers={"Content-Disposition": f'attachment; filename="experiment-{experiment_id}.rrd"',
                                 "Cache-Control": "no-store"})


def _experiment_recording(request: Request, experiment_id: int) -> bytes:
    from service.pages import recording  # rerun-sdk loads with the first recording, not at start-up

    with _db(request) as session:
        experiment = queries.experiments.get(session, experiment_id=experiment_id)
        maps: dict[int, dict] = {}
        runs = []
        for run in queries.experiments.recording_runs(session, experiment_id=experiment_id, limit=MAX_RECORDING_RUNS):
            if run.map_id not in maps:
                record = queries.maps.get(session, map_id=run.map_id)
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
        name = queries.experiments.get(session, experiment_id=experiment_id).name
    return render(
        request,
        viewer,
        "rerun.html",
        title=f"Experiment {experiment_id}",
        name=name,
        back=f"{ROOT}/experiments/{experiment_id}",
        recording=f"{ROOT}/experiments/{experiment_id}/{protocol.RECORDING_FILE}",
        viewer_version=rerun_viewer_version(),
    )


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
            run, _job, _name = queries.runs.get(session, run_id=from_run)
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
                experiment, _ = submission.submit_experiment(session, body=checked, idempotency_key=None,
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
