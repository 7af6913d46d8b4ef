"""result.json: the same document for local and served runs (its schema is
``beaconlib.results``, which the service validates completions with)."""

from __future__ import annotations

from pathlib import Path

from beaconlib import protocol, result_document, validate_result

__all__ = ["write_result"]


def write_result(path: Path, result: dict) -> dict:
    """Validate ``result`` as a ResultDocument and write it; returns the document."""
    doc = result_document(result)
    validate_result(doc)
    Path(path).write_bytes(protocol.result_file_bytes(doc))  # the bytes the service keeps from the completion
    return doc
