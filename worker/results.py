"""result.json: the same document for local and served runs, with its JSON Schema.

The schema itself is ``beaconlib.results`` (the service validates completions with it)."""

from __future__ import annotations

import json
from pathlib import Path

from beaconlib import (
    BeaconOut,
    GridOut,
    PlacementOut,
    ResultDocument,
    clean,
    result_document,
    result_json_schema,
    validate_result,
)

__all__ = ["BeaconOut", "GridOut", "PlacementOut", "ResultDocument", "clean", "result_json_schema",
           "validate_result", "write_result"]


def write_result(path: Path, result: dict) -> dict:
    """Validate ``result`` as a ResultDocument and write it; returns the document."""
    doc = result_document(result)
    validate_result(doc)
    Path(path).write_text(json.dumps(doc, indent=1))
    return doc
