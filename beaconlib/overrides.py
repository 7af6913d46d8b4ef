"""Dotted spec paths: ``set_path(spec, "training.lr", 0.01)``, what a sweep point and a CLI
``--set training.lr=0.01`` both do to a spec dict before it is validated (so a bad value is
refused by the spec's own validation, with its path).

``parse_assignment("training.iterations=200")`` reads the value as JSON where it is JSON
(numbers, true/false/null, lists, quoted strings) and as the plain string otherwise
(``map=map2``, ``placement.layout=nbp:beacon9``)."""

from __future__ import annotations

import json
from typing import Any

from beaconlib.errors import BeaconLabError


def set_path(spec: dict, dotted: str, value: Any, field: str | None = None) -> None:
    """Set ``spec[a][b][c] = value`` for ``dotted`` = ``a.b.c``, making missing sections.
    Refuses (``BeaconLabError`` naming ``field``, default the path) a malformed path or one
    that descends into a value that is not a section."""
    field = field or dotted
    keys = dotted.split(".")
    if not dotted or any(not k for k in keys):
        raise BeaconLabError(field, "must be a dotted spec path such as training.lr")
    node = spec
    for key in keys[:-1]:
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if not isinstance(child, dict):
            raise BeaconLabError(field, f"{key!r} is not a section of the spec")
        node = child
    node[keys[-1]] = value


def parse_value(text: str) -> Any:
    """JSON where the text is JSON, else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_assignment(text: str) -> tuple[str, Any]:
    """``PATH=VALUE`` -> (path, value); ``BeaconLabError`` on anything else."""
    path, sep, value = text.partition("=")
    if not sep or not path.strip():
        raise BeaconLabError("--set", f"{text!r}: expected PATH=VALUE, e.g. training.iterations=2000")
    return path.strip(), parse_value(value)
