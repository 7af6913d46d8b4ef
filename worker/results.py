"""result.json: the same document for local and served runs (its schema is
``beaconlib.results``, which the service validates completions with)."""

from __future__ import annotations

import json
from pathlib import Path

from beaconlib import result_document, validate_result

__all__ = ["write_result"]


def write_result(path: Path, result: dict) -> dict:
    """Validate ``result`` as a ResultDocument and write it; returns the document."""
    doc = result_document(result)
    validate_result(doc)
    Path(path).write_text(json.dumps(doc, indent=1))
    return doc
