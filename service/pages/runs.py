"""The runs: one run (its curves, error map, placement, what the placement answers, files), its
cancel and retry, compare, and the leaderboard of runs."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import Form, Query, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response

from beaconlib import (
    JobState,
    channel_colour,
    config_settings,
    protocol,
)
from service import actions, metric_points, queries, sheets
from service.artifacts import listed, trusted
from service.errors import NotFound
from service.models import MapRecord
from service.pages.assets import rerun_viewer_version
from service.pages.common import CURVES, ROOT, _db, cell, render, router
from service.pages.session import (
    reader,
    submitter,
)
from service.pages.sign_in import safe_next
from service.params import DbId
from service.render import (
    RenderError,
    error_map_top,
)
from service.text import first_line

# -- runs ---------------------------------------------------------------------------------------

def _result_doc(session, store, run_id: int) -> dict | None:
    """The run's result for its environment section; one that cannot be read shows none."""
    try:
        return sheets.result_document(session, store, run_id)
    except RenderError:
        return None


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(request: Request, run_id: DbId):
    viewer = reader(request)
    with _db(request) as session:
        run, job, map_name = queries.runs.get(session, run_id=run_id)
        artifacts = [a for a in queries.artifacts.of_run(session, run_id=run_id)
                     if listed(a.name, viewer.scopes)]
        doc = _result_doc(session, request.app.state.store, run_id) if job.state == JobState.SUCCEEDED else None
        record = queries.maps.get(session, map_id=run.map_id)
        experiment_name = queries.experiments.get(session, experiment_id=run.experiment_id).name
        context = dict(
            run=run,
            job=job,
            state=str(job.state),
            map_name=map_name,
            experiment_name=experiment_name,
            spec_json=json.dumps(run.spec, indent=2, sort_keys=True),
            metrics=run.metrics or {},
            environment=(doc or {}).get("environment") or {},
            artifacts=artifacts,
            error=first_line(job.error),
            has_error_map=run.error_map is not None,
            has_recording=any(a.name == protocol.RECORDING_FILE for a in artifacts),
            placements=f"{ROOT}/runs/{run_id}/files/{protocol.PLACEMENTS_FILE}"
            if any(a.name == protocol.PLACEMENTS_FILE for a in artifacts)
            else None,
            channel_colours=json.dumps({c: _hex(c) for c in range(max(run.channels, 1))}),
            plan=_plan_svg(record, (run.placement or {}).get("beacons", [])) if record else None,
            worker=job.lease_owner if trusted(viewer.scopes) else None,
            live=not JobState(job.state).final,
            curves=CURVES,
            can_cancel=viewer.can_submit and not JobState(job.state).final,
            can_retry=viewer.can_submit and JobState(job.state).retryable,
            report=placement_view(doc, run.metrics or {}),
            survey=survey_view(doc),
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
        run, job, _ = queries.runs.get(session, run_id=run_id)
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


SURVEY_COLUMNS = (("mean", "mean"), ("median", "median"), ("p75", "P75 (EvAAL)"), ("p95", "CE95 (ISO/IEC 18305)"),
                  ("penalised_p75", "P75, 15 m a floor missed"), ("floor_hit_rate", "floor hit rate"))


def survey_view(doc: dict | None) -> dict | None:
    """What the run page shows of a survey run: every method's test errors in metres (the
    pick marked, with each method's validation P75, the only figure the pick read), then the
    ten-line reference kNN and chance on the same test points."""
    survey = (doc or {}).get("survey")
    if not isinstance(survey, dict) or not isinstance(survey.get("methods"), dict):
        return None
    methods, baselines = survey["methods"], survey.get("baselines") or {}
    pick = survey.get("pick") or {}
    validation = dict(zip(pick.get("values") or [], pick.get("scores") or [], strict=False))
    columns = [(key, label) for key, label in SURVEY_COLUMNS
               if any(key in row for row in [*methods.values(), *baselines.values()])]
    best = (survey.get("dataset") or {}).get("best_method")
    rows = [{"name": name, "stats": stats, "validation": validation.get(name), "best": name == best, "baseline": False}
            for name, stats in methods.items()]
    rows += [{"name": name, "stats": stats, "validation": None, "best": False, "baseline": True}
             for name, stats in baselines.items()]
    reference = (baselines.get("reference-knn") or {}).get("p75")
    ratio = methods[best]["p75"] / reference if best in methods and reference else None
    return {"columns": columns, "rows": rows, "best": best, "ratio": ratio, "picked_by": pick.get("by"),
            "held_out": pick.get("held_out_samples")}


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
    with _db(request) as session:
        path, content_type = actions.artifact_file(session, request.app.state.store, run_id, name, viewer.scopes)
    return FileResponse(path, media_type=content_type, filename=name)


def _run_form(request: Request, run_id: int, csrf: str, action) -> RedirectResponse:
    """A run's state-changing form: a submitter's, with the session's CSRF token; the shared
    ``action`` (``service.actions``), then back to the page it came from."""
    submitter(request, csrf)
    with _db(request) as session:
        action(session, run_id)
    return RedirectResponse(_back(request, f"{ROOT}/runs/{run_id}"), status_code=303)


@router.post("/runs/{run_id}/cancel")
def cancel_run(request: Request, run_id: DbId, csrf: Annotated[str, Form(max_length=200)] = ""):
    return _run_form(request, run_id, csrf, actions.cancel_run)


@router.post("/runs/{run_id}/retry")
def retry_run(request: Request, run_id: DbId, csrf: Annotated[str, Form(max_length=200)] = ""):
    return _run_form(request, run_id, csrf, actions.retry_run)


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
        run, _job, _ = queries.runs.get(session, run_id=run_id)
        if queries.artifacts.named(session, run_id=run_id, name=protocol.RECORDING_FILE) is None:
            raise NotFound(f"run {run_id} has no recording (yet)")
    return render(
        request,
        viewer,
        "rerun.html",
        title=f"Run {run_id}",
        name=run.spec.get("name") if run.spec else "",
        back=f"{ROOT}/runs/{run_id}",
        recording=f"{ROOT}/runs/{run_id}/files/{protocol.RECORDING_FILE}",
        viewer_version=rerun_viewer_version(),
    )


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
            r, job, map_name = queries.runs.get(session, run_id=rid)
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
    return {str(rid): ", ".join(f"{k}={cell(values[i])}" for k, values in keys) or "same configuration"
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
