"""A sweep run locally: ``beacon-worker run spec.json --sweep seed=0,1,2,3`` (or a ``sweep``
section in the file) expands to one spec per point, and the points that can train as one
model (``beaconlib.group_key``) run in groups of up to ``--group``, each point's files in
``<out>/point-NNN``: the numbers each point would get alone, for much less than the sum of
its runs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from pydantic import ValidationError

from beaconlib import (
    BeaconLabError,
    Cancelled,
    ExperimentSpec,
    expand_sweep,
    format_validation_error,
    group_specs,
    parse_spec,
)
from worker.runner import RunHooks, RunOutcome, run_group_specs, run_spec
from worker.specfile import SpecFileError

Progress = Callable[[int, int, int, dict], None]  # (point, iteration, total, metrics)


def sweep_specs(data: dict, sweep: dict, path: str | Path) -> list[tuple[dict, ExperimentSpec]]:
    """(point, spec) per point of ``sweep`` over the spec ``data``; a bad sweep or a point
    that does not validate is a one-line ``SpecFileError`` naming the file and the path."""
    try:
        points = expand_sweep(data, sweep)
    except BeaconLabError as exc:
        raise SpecFileError(f"{path}: {exc}") from None
    specs = []
    for point, spec_data in points:
        try:
            specs.append((point, parse_spec(spec_data)))
        except ValidationError as exc:
            where = ", ".join(f"{k}={v!r}" for k, v in point.items())
            raise SpecFileError(f"{path}: sweep point {where}: {format_validation_error(exc)}") from None
    return specs


def run_sweep(specs: list[ExperimentSpec], out_dir: Path, *, group: int, device: str | None = None,
              progress: Progress | None = None) -> list[RunOutcome]:
    """Run every point (grouped where they can be); the outcomes in point order. A point
    that fails stops the sweep with its error."""
    out_dir = Path(out_dir)
    outcomes: dict[int, RunOutcome] = {}
    for members in group_specs(specs, group):
        dirs = [out_dir / f"point-{i:03d}" for i in members]
        hooks = [RunHooks(progress=_point_progress(progress, i)) for i in members]
        if len(members) == 1:
            outcomes[members[0]] = run_spec(specs[members[0]], dirs[0], device=device, hooks=hooks[0])
            continue
        results = run_group_specs([specs[i] for i in members], dirs, device=device, hooks=hooks)
        for i, result in zip(members, results, strict=True):
            if isinstance(result, Cancelled):
                raise result
            outcomes[i] = result
    return [outcomes[i] for i in range(len(specs))]


def _point_progress(progress: Progress | None, point: int):
    if progress is None:
        return None
    return lambda iteration, total, metrics: progress(point, iteration, total, metrics)
