"""A run's pictures (its error map, its install sheet), its placement as the list to mount and
what its result says of it, for the API and the pages alike (one rule, one cache key, one
status for what cannot be drawn)."""

from __future__ import annotations

import json
from dataclasses import dataclass

from beaconlib import protocol, sheet_csv
from service import queries
from service.errors import Conflict, NotFound
from service.models import MapRecord
from service.render import RenderError, error_map_png, install_sheet_png, survey_png

MAX_RESULT_BYTES = 64 * 2**20  # a result.json read for a section: larger ones are not parsed here


def result_document(session, store, run_id: int) -> dict | None:
    """A run's stored ``result.json`` as a dict (None without one, or past ``MAX_RESULT_BYTES``);
    a file that cannot be read, or is no JSON object, is a ``RenderError``. The one reader of
    stored results: the API's sections, the pictures and the run page all come through here."""
    artifact = queries.artifacts.named(session, run_id=run_id, name=protocol.RESULT_FILE)
    if artifact is None or artifact.size > MAX_RESULT_BYTES:
        return None
    try:
        doc = json.loads(store.path(artifact.sha256).read_bytes())
    except (OSError, ValueError):
        raise RenderError("the run's result.json cannot be read") from None
    if not isinstance(doc, dict):
        raise RenderError("the run's result.json is not a JSON object")
    return doc


def result_section(session, store, run_id: int, name: str) -> dict | None:
    """The ``name`` section of a run's stored ``result.json`` (None without one); a file that
    cannot be read is a ``RenderError``."""
    section = (result_document(session, store, run_id) or {}).get(name)
    return section if isinstance(section, dict) else None


@dataclass(frozen=True)
class Sheet:
    body: bytes
    media_type: str
    filename: str


SCALE_DIGITS = 3  # a colour scale's top is drawn (and cached) to 3 significant digits


def picture_options(scale_max: float | None, title: str | None) -> tuple[float | None, str | None]:
    """The options a picture is drawn with, normalized, so that options that draw the same
    picture share its cache entry: the scale's top to ``SCALE_DIGITS`` significant digits,
    the title with its runs of white space as one space."""
    scale = None if scale_max is None else float(f"{scale_max:.{SCALE_DIGITS}g}")
    words = " ".join(title.split()) if title else ""
    return scale, words or None


def error_map_picture(session, store, pictures, run_id: int, scale_max: float | None = None,
                      title: str | None = None) -> bytes:
    """The run's error map as a PNG over its floor plan with the beacons, drawn once per run,
    finish and (normalized) options, then cached; a survey run's test points coloured by the
    best method's error (the options apply to localization pictures). 404 without an error
    map, 409 when what is stored cannot be drawn."""
    run, job, _name = queries.runs.get(session, run_id=run_id)
    if run.error_map is None:
        raise NotFound("this run has no error map (yet)")
    scale_max, title = picture_options(scale_max, title)
    key = ("error-map", run.id, str(job.finished_at), run.map_id, scale_max, title)
    png = pictures.get(key)
    if png is None:
        record = session.get(MapRecord, run.map_id)
        try:
            survey = result_section(session, store, run.id, "survey") if run.kind == "survey" else None
            if survey is not None:
                png = survey_png(record.width, record.height, record.walls, survey)
            else:
                png = error_map_png(run.error_map, record.width, record.height, record.walls, run.placement,
                                    hi=scale_max, title=title)
        except RenderError as exc:  # what was stored cannot be drawn
            raise Conflict(f"run {run_id}: {exc}") from None
        pictures.put(key, png)
    return png


def install_sheet(session, store, pictures, run_id: int, format: str) -> Sheet:
    """The run's install sheet as CSV (``format`` "csv") or PNG ("png", drawn once per run and
    finish); 404 without a placement, 409 when the stored one cannot be drawn."""
    run, job, _name = queries.runs.get(session, run_id=run_id)
    if run.placement is None:
        raise NotFound("this run has no placement (yet)")
    try:
        design = result_section(session, store, run.id, "design")
    except RenderError:
        design = None  # the sheet without the engine's columns
    if format == "csv":
        return Sheet(sheet_csv(run.placement, design).encode(), "text/csv", f"run-{run.id}-install-sheet.csv")
    key = ("install-sheet", run.id, str(job.finished_at), run.map_id)
    png = pictures.get(key)
    if png is None:
        record = session.get(MapRecord, run.map_id)
        try:
            png = install_sheet_png(record.width, record.height, record.walls, run.placement, design)
        except RenderError as exc:
            raise Conflict(f"run {run_id}: {exc}") from None
        pictures.put(key, png)
    return Sheet(png, "image/png", f"run-{run.id}-install-sheet.png")


def placement_report(session, store, run_id: int) -> dict:
    """``design`` and ``failures`` of the run's result (each None where it has none) and the
    placement metrics; 404 for a run with none of them, 409 for an unreadable result."""
    run, _job, _name = queries.runs.get(session, run_id=run_id)
    try:
        design = result_section(session, store, run.id, "design")
        failures = result_section(session, store, run.id, "failures")
    except RenderError as exc:
        raise Conflict(f"run {run_id}: {exc}") from None
    if run.placement is None and design is None and failures is None:
        raise NotFound("this run has no placement (yet)")
    metrics = {k: v for k, v in (run.metrics or {}).items()
               if k in ("rmse", "p75_error", "crlb_bound", "chance_rmse") or k.startswith("failure_")}
    return {"design": design, "failures": failures, "metrics": metrics}
