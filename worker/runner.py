"""Run one spec to its artifacts: ``result.json``, ``recording.rrd`` and checkpoints.

Checkpoints hold only what ``torch.load(..., weights_only=True)`` accepts (tensors, dicts,
lists, tuples, numbers, strings): a checkpoint that came over the network is never
unpickled beyond that, so a crafted file cannot run code in the worker."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from beaconlib import (
    BeaconLabError,
    Cancelled,
    ExperimentSpec,
    FloorPlan,
    Member,
    Outcome,
    Survey,
    load_map,
    protocol,
    run_experiment,
    run_group,
    sheet_csv,
    stop_when,
)
from worker.client import file_sha256, one_line
from worker.recording import RunRecording
from worker.results import write_result

CHECKPOINT_FORMAT = 1
_NDARRAY = "__ndarray__"  # a numpy array travels as {"__ndarray__": tensor}
_PLAIN = (type(None), bool, int, float, complex, str, bytes, torch.Size, torch.dtype, torch.device)


class CheckpointError(Exception):
    """A checkpoint that cannot be used: unreadable, not weights-only, a checksum mismatch
    or not this format. Nothing in the file was executed."""


@dataclass
class RunHooks:
    """What a caller wants to hear about while the run goes (all optional)."""

    progress: Callable[[int, int, dict], None] | None = None  # (iteration, total, metrics); total 0: unknown
    checkpoint: Callable[[Path], None] | None = None  # a checkpoint file was written
    should_stop: Callable[[], bool] | None = None  # True: checkpoint and stop now
    metrics: Callable[[int, dict], None] | None = None
    # a grouped run left its group early: (what stopped it: False for a stop, or its exception)
    left: Callable[[object], None] | None = None


@dataclass
class Finished:
    """A finished run's files: its result (as written), where it and the recording are."""

    result: dict
    result_path: Path
    recording_path: Path
    logging_seconds: float
    snapshots: list = field(default_factory=list)
    placements_path: Path | None = None  # the snapshots as JSON, for the service's run page


@dataclass(frozen=True)
class Ended:
    """How one run ended, as one value built where it ends (``run_alone``,
    ``run_group_specs``) and read by all that comes after (a sweep's table, the serving loop's
    report to the service): its ``outcome``; when it finished, its files (``finished``); when
    it stopped, the ``Cancelled`` that stopped it in ``error`` and the checkpoint written
    first (``checkpoint``, when it had training state: what a resumed attempt starts from);
    when it failed, the exception in ``error`` and whether another attempt may do better
    (``retryable``)."""

    outcome: Outcome
    finished: Finished | None = None
    error: BaseException | None = None
    checkpoint: Path | None = None

    @classmethod
    def of(cls, raw: object) -> Ended:
        """What a group member's raw end (``beaconlib.run_group``: a result, a stop or an
        exception) is, without its files (the one place that sorts raw ends)."""
        outcome = Outcome.of(raw)
        return cls(outcome, error=raw if isinstance(raw, BaseException) else None)

    @classmethod
    def failed(cls, error: BaseException) -> Ended:
        return cls(Outcome.FAILED, error=error)

    @property
    def retryable(self) -> bool:
        """A failure another attempt may not repeat: the spec's or its data's own error
        (``BeaconLabError``, ``ValueError``) would fail again; anything else may be transient."""
        return self.outcome is Outcome.FAILED and not isinstance(self.error, BeaconLabError | ValueError)



def write_placements(path: Path, snapshots: list) -> Path:
    """``{"snapshots": [{"iteration", "beacons": [{x, y, channel}]}]}``: a learned placement's
    evolution, which the run page's slider steps through."""
    doc = {"snapshots": [{"iteration": int(it), "beacons": [
        {"x": float(b["x"]), "y": float(b["y"]), "channel": int(b["channel"])} for b in (p.get("beacons") or [])]}
        for it, p in snapshots]}
    path.write_text(json.dumps(doc, separators=(",", ":")))
    return path


# -- checkpoints ------------------------------------------------------------------------------
def _to_safe(value, where: str):
    """``value`` in the types weights-only loading accepts (numpy arrays become tensors)."""
    if isinstance(value, np.generic):  # before the plain types: np.float64 is a float
        return value.item()
    if isinstance(value, (torch.Tensor, *_PLAIN)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise TypeError(f"checkpoint: {where} is an object array, which weights-only loading refuses")
        return {_NDARRAY: torch.from_numpy(np.ascontiguousarray(value))}
    if isinstance(value, dict):
        return {_to_safe(k, f"{where} key"): _to_safe(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        items = [_to_safe(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    raise TypeError(f"checkpoint: {where} is a {type(value).__name__}, which weights-only loading refuses")


def _from_safe(value):
    if isinstance(value, dict):
        if len(value) == 1 and _NDARRAY in value and isinstance(value[_NDARRAY], torch.Tensor):
            return value[_NDARRAY].numpy()
        return {k: _from_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_safe(v) for v in value]
    if isinstance(value, tuple):
        return tuple(_from_safe(v) for v in value)
    return value


def save_checkpoint(path: Path, state: dict, snapshots: list) -> Path:
    doc = {"format": CHECKPOINT_FORMAT, "trainer": _to_safe(state, "trainer"),
           "snapshots": [[int(it), _to_safe(payload, f"snapshots[{it}]")] for it, payload in snapshots]}
    tmp = path.with_suffix(".tmp")
    torch.save(doc, tmp)
    tmp.replace(path)  # a crash mid-write never leaves a torn checkpoint
    return path


def load_checkpoint(path: Path, sha256: str | None = None) -> dict:
    """``{"trainer": state, "snapshots": [(iteration, placement), ...]}`` from ``path``,
    loaded weights-only; with ``sha256``, the file must have that digest first. Raises
    :class:`CheckpointError` for anything else."""
    path = Path(path)
    try:
        if sha256 is not None:
            actual = file_sha256(path)
            if actual != sha256.lower():
                raise CheckpointError(f"checkpoint {path.name}: sha256 {actual} does not match the expected {sha256}")
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except CheckpointError:
        raise
    except Exception as exc:  # torch raises UnpicklingError, RuntimeError, EOFError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"checkpoint {path.name} refused: not a weights-only checkpoint "
                              f"({type(exc).__name__}: {one_line(first, 300)})") from None
    if not (isinstance(doc, dict) and isinstance(doc.get("trainer"), dict)
            and isinstance(doc.get("snapshots"), list | tuple)):
        raise CheckpointError(f"checkpoint {path.name} refused: not a Beacon Lab checkpoint (no trainer state)")
    try:
        snapshots = [(int(it), _from_safe(payload)) for it, payload in doc["snapshots"]]
    except (TypeError, ValueError):
        raise CheckpointError(f"checkpoint {path.name} refused: malformed snapshots") from None
    return {"trainer": _from_safe(doc["trainer"]), "snapshots": snapshots}


# -- one run ----------------------------------------------------------------------------------
def threading_environment() -> dict:
    """The thread pool the run had and the threading flags it ran under (worker/threads.py)."""
    return {"threads": torch.get_num_threads(), "omp_dynamic": os.environ.get("OMP_DYNAMIC"),
            "mkl_dynamic": os.environ.get("MKL_DYNAMIC"), "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}


class _RunFiles:
    """One run's outputs while it goes: snapshots kept, checkpoints written (and announced
    to ``hooks``), metrics and progress passed on; then ``finish`` writes the recording and
    ``result.json``."""

    def __init__(self, spec: ExperimentSpec, out_dir: Path, hooks: RunHooks, resume: Path | dict | None):
        self.spec, self.out_dir, self.hooks = spec, Path(out_dir), hooks
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.state, self.snapshots = None, []
        if resume is not None:
            saved = resume if isinstance(resume, dict) else load_checkpoint(resume)
            self.state, self.snapshots = saved["trainer"], list(saved["snapshots"])
        self.total = spec.progress_total

    def callback(self, kind: str, iteration: int, payload: dict):
        hooks = self.hooks
        if kind == "snapshot":
            self.snapshots.append((iteration, payload))
        elif kind == "checkpoint":
            self.checkpoint(payload)
        elif kind == "metrics":
            if hooks.metrics:
                hooks.metrics(iteration, payload)
            if hooks.progress:
                hooks.progress(iteration, self.total, payload)
        return self.should_stop()

    def should_stop(self) -> bool:
        return bool(self.hooks.should_stop and self.hooks.should_stop())

    def checkpoint(self, state: dict) -> Path:
        path = save_checkpoint(self.out_dir / protocol.CHECKPOINT_FILE, state, self.snapshots)
        if self.hooks.checkpoint:
            self.hooks.checkpoint(path)
        return path

    def cancelled(self, stop: Cancelled) -> Ended:
        """Write the checkpoint a stop carries (when it has training state); the stop, ended."""
        path = self.checkpoint(stop.state) if stop.state is not None else None
        return Ended(Outcome.STOPPED, error=stop, checkpoint=path)

    def finish(self, result: dict, plan: FloorPlan | None, provenance: dict | None) -> Finished:
        result["environment"] = {**result.get("environment", {}), **threading_environment(), **(provenance or {})}
        started = time.perf_counter()
        recording = RunRecording(self.out_dir / protocol.RECORDING_FILE, name=self.spec.name, plan=plan,
                                 channels=self.spec.channels)
        recording.result(result, self.snapshots)
        recording.close()
        result["timing"]["logging_seconds"] = recording.seconds
        result["timing"]["recording_write_seconds"] = time.perf_counter() - started
        doc = write_result(self.out_dir / protocol.RESULT_FILE, result)
        placements = (
            write_placements(self.out_dir / protocol.PLACEMENTS_FILE, self.snapshots) if self.snapshots else None
        )
        if doc.get("placement"):  # the list to mount, beside the result (served runs: GET .../install-sheet)
            (self.out_dir / protocol.INSTALL_SHEET_FILE).write_text(sheet_csv(doc["placement"], doc.get("design")))
        return Finished(doc, self.out_dir / protocol.RESULT_FILE, self.out_dir / protocol.RECORDING_FILE,
                        recording.seconds, self.snapshots, placements)


def run_spec(
    spec: ExperimentSpec, out_dir: Path, *, plan: FloorPlan | None = None, device: str | None = None,
    resume: Path | dict | None = None, hooks: RunHooks | None = None, provenance: dict | None = None,
    survey: Survey | None = None,
) -> Finished:
    """Run ``spec``; raises ``Cancelled`` when ``hooks.should_stop`` says so, at the next
    callback or ``beaconlib.interrupt.check()``, after writing a checkpoint when there is
    training state. ``resume``: a checkpoint file, or one ``load_checkpoint``
    already read. ``provenance``: short scalars added to the result's ``environment`` (e.g.
    the digest of the checkpoint a served run resumed from). ``survey``: a survey spec's
    dataset, already loaded (the worker's download of a stored one)."""
    ended = run_alone(spec, out_dir, propagate=(Exception,), plan=plan, device=device, resume=resume, hooks=hooks,
                      provenance=provenance, survey=survey)
    if ended.outcome is Outcome.STOPPED:
        raise ended.error
    return ended.finished


def run_alone(
    spec: ExperimentSpec, out_dir: Path, *, propagate: tuple[type[BaseException], ...] = (),
    plan: FloorPlan | None = None, device: str | None = None, resume: Path | dict | None = None,
    hooks: RunHooks | None = None, provenance: dict | None = None, survey: Survey | None = None,
) -> Ended:
    """``run_spec`` to how it ended: finished with its files, stopped with its checkpoint
    written, or failed with its exception (its build, training, evaluation or files).
    ``propagate``: exceptions that are not the run's to absorb (a refused token), raised on."""
    try:
        files = _RunFiles(spec, out_dir, hooks or RunHooks(), resume)
        if plan is None and spec.needs_map:
            plan = load_map(spec.map)
        # the predicate also reaches long builds (geometry, kNN databases) that have no callback
        stopping = stop_when(files.should_stop) if files.hooks.should_stop else nullcontext()
        try:
            with stopping:
                result = run_experiment(spec, plan=plan, callback=files.callback, resume=files.state, device=device,
                                        survey=survey)
        except Cancelled as stop:
            return files.cancelled(stop)
        return Ended(Outcome.FINISHED, finished=files.finish(result, plan, provenance))
    except propagate:
        raise
    except Cancelled as stop:  # a stop outside the training (its files): nothing to checkpoint
        return Ended(Outcome.STOPPED, error=stop)
    except Exception as exc:
        return Ended.failed(exc)


@dataclass
class GroupRun:
    """One spec of a group to run to its files: where they go, what the caller hears, the
    checkpoint it resumes from (a file, or one ``load_checkpoint`` read) and its provenance
    (``run_spec``'s)."""

    spec: ExperimentSpec
    out_dir: Path
    hooks: RunHooks = field(default_factory=RunHooks)
    resume: Path | dict | None = None
    provenance: dict | None = None


def run_group_specs(runs: list[GroupRun], *, plan: FloorPlan | None = None,
                    device: str | None = None) -> list[Ended]:
    """``run_spec`` for specs of one group key (``beaconlib.group_key``), trained as one
    (``beaconlib.run_group``): per run how it ended (``Ended``: finished, stopped with its
    checkpoint written first, or failed). A run's hooks stop only that run (its build,
    training and evaluation); ``hooks.left`` hears at once (an ``Ended`` without files) of
    one that leaves the group early. Resumed runs start at one iteration."""
    files = [_RunFiles(r.spec, r.out_dir, r.hooks, r.resume) for r in runs]
    if plan is None:
        plan = load_map(runs[0].spec.map)

    def on_leave(i: int, outcome: object) -> None:
        if files[i].hooks.left:
            files[i].hooks.left(Ended.of(outcome))

    members = [Member(f.spec, callback=f.callback, resume=f.state, stop=f.should_stop if f.hooks.should_stop else None)
               for f in files]
    parts = run_group(members, plan=plan, on_leave=on_leave, device=device)
    out: list[Ended] = []
    for f, part, run in zip(files, parts, runs, strict=True):
        try:
            ended = Ended.of(part)
            if ended.outcome is Outcome.STOPPED:
                ended = f.cancelled(part)
            elif ended.outcome is Outcome.FINISHED:
                ended = Ended(Outcome.FINISHED, finished=f.finish(part, plan, run.provenance))
        except Exception as exc:  # writing this member's files: its failure alone
            ended = Ended.failed(exc)
        out.append(ended)
    return out
