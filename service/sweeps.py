"""Sweep expansion for submissions: ``beaconlib.sweeps`` (shared with local runs), its errors
as ``SweepError`` with the field's path."""

from __future__ import annotations

from typing import Any

from beaconlib import MAX_SWEEP_POINTS, BeaconLabError, expand_sweep, sweep_points
from beaconlib import set_path as set_field

__all__ = ["MAX_SWEEP_POINTS", "SweepError", "count", "expand", "set_path", "sweep_loc"]
count = sweep_points


def sweep_loc(point: dict, loc) -> list:
    """Where a sweep point's refusal is reported: at the swept key the refused field lies
    under, or that lies under the refused section (``loc`` ``("survey",)`` for a swept
    ``survey.dataset``), as ``["body", "sweep", "training", "lr"]``; else at its first swept
    key (the refusal comes of the combination)."""
    loc = tuple(str(part) for part in loc)
    for key in point:
        path = tuple(key.split("."))
        if loc[:len(path)] == path or path[:len(loc)] == loc:
            return ["body", "sweep", *path]
    return ["body", "sweep", *next(iter(point)).split(".")]


class SweepError(ValueError):
    """A sweep that cannot be expanded, at ``loc`` (``path`` is its dotted view)."""

    def __init__(self, loc: tuple, message: str):
        super().__init__(message)
        self.loc = tuple(loc)

    @property
    def path(self) -> str:
        return ".".join(str(p) for p in self.loc)


def set_path(spec: dict, dotted: str, value: Any) -> None:
    try:
        set_field(spec, dotted, value, field=f"sweep.{dotted}")
    except BeaconLabError as exc:
        raise SweepError(exc.loc, exc.message) from None


def expand(spec: dict, sweep: dict[str, list] | None) -> list[tuple[dict, dict]]:
    """[(point, spec_with_point_applied)], one per combination (one point when no sweep)."""
    try:
        return expand_sweep(spec, sweep)
    except BeaconLabError as exc:
        raise SweepError(exc.loc, exc.message) from None
