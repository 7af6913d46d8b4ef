"""Sweep expansion: a mapping of dotted spec paths to value lists -> the cartesian product."""

from __future__ import annotations

import copy
import itertools
from typing import Any

from beaconlib import BeaconLabError
from beaconlib import set_path as set_field

MAX_SWEEP_POINTS = 1000


class SweepError(ValueError):
    def __init__(self, path: str, message: str):
        super().__init__(message)
        self.path = path


def set_path(spec: dict, dotted: str, value: Any) -> None:
    try:
        set_field(spec, dotted, value, field=f"sweep.{dotted}")
    except BeaconLabError as exc:
        raise SweepError(exc.field, exc.message) from None


def count(sweep: dict[str, list] | None) -> int:
    """How many points a sweep makes (1 without one)."""
    total = 1
    for values in (sweep or {}).values():
        total *= len(values)
    return total


def expand(spec: dict, sweep: dict[str, list] | None) -> list[tuple[dict, dict]]:
    """[(point, spec_with_point_applied)], one per combination (one point when no sweep)."""
    if not sweep:
        return [({}, copy.deepcopy(spec))]
    keys = list(sweep)
    for key in keys:
        if not key or any(not part for part in key.split(".")):
            raise SweepError(f"sweep.{key}", "must be a dotted spec path such as training.lr")
    total = 1
    for key in keys:
        total *= len(sweep[key])
    if total > MAX_SWEEP_POINTS:
        raise SweepError("sweep", f"{total} points; at most {MAX_SWEEP_POINTS}")
    out = []
    for values in itertools.product(*(sweep[k] for k in keys)):
        point = dict(zip(keys, values, strict=True))
        s = copy.deepcopy(spec)
        for key, value in point.items():
            set_path(s, key, value)
        out.append((point, s))
    return out
