"""A run's placement as the list to mount (the install sheet) and what its result says of it,
for the API and the pages alike (one rule, one cache key)."""

from __future__ import annotations

import json
from dataclasses import dataclass

from sqlalchemy import select

from beaconlib import protocol, sheet_csv
from service import crud
from service.errors import Conflict, NotFound
from service.models import Artifact, MapRecord
from service.render import RenderError, install_sheet_png

MAX_RESULT_BYTES = 64 * 2**20  # a result.json read for a section: larger ones are not parsed here


def result_section(session, store, run_id: int, name: str) -> dict | None:
    """The ``name`` section of a run's stored ``result.json`` (None without one); a file that
    cannot be read is a ``RenderError``."""
    artifact = session.scalar(select(Artifact).where(Artifact.run_id == run_id, Artifact.name == protocol.RESULT_FILE))
    if artifact is None or artifact.size > MAX_RESULT_BYTES:
        return None
    try:
        section = json.loads(store.path(artifact.sha256).read_bytes()).get(name)
    except (OSError, ValueError, AttributeError):
        raise RenderError("the run's result.json cannot be read") from None
    return section if isinstance(section, dict) else None


@dataclass(frozen=True)
class Sheet:
    body: bytes
    media_type: str
    filename: str


def install_sheet(session, store, pictures, run_id: int, format: str) -> Sheet:
    """The run's install sheet as CSV (``format`` "csv") or PNG ("png", drawn once per run and
    finish); 404 without a placement, 409 when the stored one cannot be drawn."""
    run, job, _name = crud.get_run(session, run_id=run_id)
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
    run, _job, _name = crud.get_run(session, run_id=run_id)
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
