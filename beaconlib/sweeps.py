"""Sweeps: a mapping of dotted spec paths to value lists -> one spec per point of their
cartesian product. The service queues one run per point; ``beacon-worker run`` trains the
points locally (grouped, see ``beaconlib.grouping``)."""

from __future__ import annotations

import copy
import itertools
from typing import Any

from beaconlib.errors import BeaconLabError
from beaconlib.overrides import set_path

MAX_SWEEP_POINTS = 1000


def count(sweep: dict[str, list] | None) -> int:
    """How many points a sweep makes (1 without one)."""
    total = 1
    for values in (sweep or {}).values():
        total *= len(values)
    return total


def expand(spec: dict, sweep: dict[str, list] | None) -> list[tuple[dict, dict]]:
    """[(point, spec_with_point_applied)], one per combination (one point when no sweep).
    A bad sweep is a ``BeaconLabError`` whose field is ``sweep.<path>``."""
    if not sweep:
        return [({}, copy.deepcopy(spec))]
    if not isinstance(sweep, dict):
        raise BeaconLabError("sweep", "must map dotted spec paths to lists of values")
    for key, values in sweep.items():
        if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
            raise BeaconLabError(f"sweep.{key}", "must be a dotted spec path such as training.lr")
        if not isinstance(values, list) or not values:
            raise BeaconLabError(f"sweep.{key}", "must be a non-empty list of values")
    total = count(sweep)
    if total > MAX_SWEEP_POINTS:
        raise BeaconLabError("sweep", f"{total} points; at most {MAX_SWEEP_POINTS}")
    keys = list(sweep)
    out = []
    for values in itertools.product(*(sweep[k] for k in keys)):
        point: dict[str, Any] = dict(zip(keys, values, strict=True))
        s = copy.deepcopy(spec)
        for key, value in point.items():
            set_path(s, key, value, field=f"sweep.{key}")
        out.append((point, s))
    return out
