"""Sweep expansion for submissions: ``beaconlib.sweeps`` (shared with local runs), its errors
as ``SweepError`` with the field's path."""

from __future__ import annotations

from typing import Any

from beaconlib import MAX_SWEEP_POINTS, BeaconLabError, expand_sweep, sweep_points
from beaconlib import set_path as set_field

__all__ = ["MAX_SWEEP_POINTS", "SweepError", "count", "expand", "set_path"]
count = sweep_points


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
