"""result.json: the same document for local and served runs, with its JSON Schema."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict


class BeaconOut(BaseModel):
    x: float
    y: float
    channel: int


class PlacementOut(BaseModel):
    channels: int
    beacons: list[BeaconOut]


class GridOut(BaseModel):
    x: list[float]
    y: list[float]
    values: list[list[float | None]]
    metric: str


class ResultDocument(BaseModel):
    """What every run writes to ``result.json``."""

    model_config = ConfigDict(extra="allow")
    kind: str
    spec: dict[str, Any]
    metrics: dict[str, Any]
    placement: PlacementOut | None = None
    error_map: GridOut | None = None
    history: dict[str, list[float]]
    curve: dict[str, list[float]] | None = None
    timing: dict[str, float]
    environment: dict[str, Any]


def result_json_schema() -> dict:
    return ResultDocument.model_json_schema()


def clean(value):
    """JSON-safe: non-finite floats become null, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_result(path: Path, result: dict) -> dict:
    doc = clean({k: v for k, v in result.items() if not k.startswith("_")})
    ResultDocument.model_validate(doc)
    Path(path).write_text(json.dumps(doc, indent=1))
    return doc
