"""Run one spec to its artifacts: ``result.json``, ``recording.rrd`` and checkpoints."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from beaconlib.experiments import Cancelled, run_experiment
from beaconlib.maps import FloorPlan, load_map
from beaconlib.specs import ExperimentSpec
from worker.recording import RunRecording
from worker.results import write_result

CHECKPOINT = "checkpoint.pt"


@dataclass
class RunHooks:
    """What a caller wants to hear about while the run goes (all optional)."""

    progress: Callable[[int, int, dict], None] | None = None  # (iteration, total, metrics)
    checkpoint: Callable[[Path], None] | None = None  # a checkpoint file was written
    should_stop: Callable[[], bool] | None = None  # True: checkpoint and stop now
    metrics: Callable[[int, dict], None] | None = None


@dataclass
class RunOutcome:
    result: dict
    result_path: Path
    recording_path: Path
    logging_seconds: float
    snapshots: list = field(default_factory=list)


def save_checkpoint(path: Path, state: dict, snapshots: list) -> Path:
    tmp = path.with_suffix(".tmp")
    torch.save({"trainer": state, "snapshots": snapshots}, tmp)
    tmp.replace(path)  # a crash mid-write never leaves a torn checkpoint
    return path


def load_checkpoint(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)


def run_spec(
    spec: ExperimentSpec, out_dir: Path, *, plan: FloorPlan | None = None, device: str | None = None,
    resume: Path | None = None, hooks: RunHooks | None = None,
) -> RunOutcome:
    """Run ``spec``; raises ``Cancelled`` (after writing a checkpoint) when asked to stop."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    hooks = hooks or RunHooks()
    needs_map = spec.kind == "localization" or (spec.kind == "beacon-selection" and spec.selection.study == "floorplan")
    if plan is None and needs_map:
        plan = load_map(spec.map)
    state, snapshots = None, []
    if resume is not None:
        saved = load_checkpoint(resume)
        state, snapshots = saved["trainer"], list(saved["snapshots"])
    total = spec.training.iterations if spec.kind == "localization" and spec.inference.kind == "learned" else 0

    def callback(kind: str, iteration: int, payload: dict):
        if kind == "snapshot":
            snapshots.append((iteration, payload))
        elif kind == "checkpoint":
            path = save_checkpoint(out_dir / CHECKPOINT, payload, snapshots)
            if hooks.checkpoint:
                hooks.checkpoint(path)
        elif kind == "metrics":
            if hooks.metrics:
                hooks.metrics(iteration, payload)
            if hooks.progress:
                hooks.progress(iteration, total, payload)
        return bool(hooks.should_stop and hooks.should_stop())

    try:
        result = run_experiment(spec, plan=plan, callback=callback, resume=state, device=device)
    except Cancelled as stop:
        if stop.state is not None:
            path = save_checkpoint(out_dir / CHECKPOINT, stop.state, snapshots)
            if hooks.checkpoint:
                hooks.checkpoint(path)
        raise
    result.pop("_trainer", None)
    started = time.perf_counter()
    recording = RunRecording(out_dir / "recording.rrd", name=spec.name, plan=plan, channels=spec.channels)
    recording.result(result, snapshots)
    recording.close()
    result["timing"]["logging_seconds"] = recording.seconds
    result["timing"]["recording_write_seconds"] = time.perf_counter() - started
    doc = write_result(out_dir / "result.json", result)
    return RunOutcome(doc, out_dir / "result.json", out_dir / "recording.rrd", recording.seconds, snapshots)
