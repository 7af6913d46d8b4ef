"""A sweep run locally: ``beacon-worker run spec.json --sweep seed=0,1,2,3`` (or a ``sweep``
section in the file) expands to one spec per point, and the points that can train as one
model (``beaconlib.group_key``) run in groups of up to ``--group``, each point's files in
``<out>/point-NNN``: the numbers each point would get alone, for much less than the sum of
its runs. A point that fails is its own failure: the others run on.

Expanding and validating a sweep (``sweep_specs``) needs no torch, so ``submit`` checks a
sweep with it in a fraction of a second; the runner loads with ``run_sweep``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ValidationError

from beaconlib import (
    BeaconLabError,
    ExperimentSpec,
    Outcome,
    expand_sweep,
    format_validation_error,
    group_specs,
    parse_spec,
)
from worker.specfile import SpecFileError

if TYPE_CHECKING:
    from worker.runner import Ended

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
              progress: Progress | None = None) -> list[Ended]:
    """Run every point (grouped where they can be); per point in point order how it ended
    (finished, or failed with the exception of its build, training, evaluation or files)
    while the other points run on. A stop (``Cancelled``) ends the sweep."""
    from worker.runner import (  # torch: only when a sweep runs
        GroupRun,
        RunHooks,
        run_alone,
        run_group_specs,
    )

    out_dir = Path(out_dir)
    outcomes: dict[int, Ended] = {}
    for members in group_specs(specs, group):
        runs = [GroupRun(specs[i], out_dir / f"point-{i:03d}", RunHooks(progress=_point_progress(progress, i)))
                for i in members]
        ends = ([run_alone(runs[0].spec, runs[0].out_dir, device=device, hooks=runs[0].hooks)] if len(runs) == 1
                else run_group_specs(runs, device=device))
        for i, ended in zip(members, ends, strict=True):
            if ended.outcome is Outcome.STOPPED:
                raise ended.error
            outcomes[i] = ended
    return [outcomes[i] for i in range(len(specs))]


def failure_line(exc: Exception) -> str:
    """A failed point's exception as one line: a ``BeaconLabError``'s field and message, else
    the exception's type and message."""
    text = " ".join(str(exc).split())
    if isinstance(exc, BeaconLabError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _point_progress(progress: Progress | None, point: int):
    if progress is None:
        return None
    return lambda iteration, total, metrics: progress(point, iteration, total, metrics)
