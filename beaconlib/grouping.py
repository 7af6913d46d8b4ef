"""Which runs can train as one model (``beaconlib.nbp.group``): a learned localizer on the
same map, kind, channels, localizer architecture, iteration count, batch size and device.
They may differ in everything else (seed, regulariser, learning rates, schedules, fixed
layouts, propagation, evaluation). The service stores the key with each job at submit and a
claim with ``max_jobs`` hands out queued jobs of one key together; ``beacon-worker run``
groups a sweep's points by it; ``partition`` is the one grouping both make, and a group
runs as a list of ``Member``s (``beaconlib.run_group``)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

from beaconlib.specs import ExperimentSpec, parse_spec

# ``callback(kind, iteration, payload)`` of a member's training (``beaconlib.nbp.training``):
# True stops it
Callback = Callable[[str, int, dict], "bool | None"]


@dataclass
class Member:
    """One run of a group: its spec, the callback its training reports to, the training
    state it resumes from (a checkpoint's ``trainer``; members of a group start at one
    iteration) and a predicate that stops its build and its evaluation (its callback stops
    its training)."""

    spec: ExperimentSpec
    callback: Callback | None = None
    resume: dict | None = None
    stop: Callable[[], bool] | None = None


def group_key(spec: ExperimentSpec) -> str | None:
    """A 32-hex-digit key shared by exactly the specs that can train together; None for
    specs that do not train a localizer (baselines, selection, network, survey), for those
    whose constants come from a survey's fit (``propagation.fit``, resolved by
    ``run_experiment``) and for compiled ones (``training.compile``, which the quick preset
    sets: a sweep groups with ``training.compile: false``)."""
    if spec.kind != "localization" or spec.inference.kind != "learned" or spec.propagation.fit is not None:
        return None
    if spec.training.compile:  # a group trains eagerly: a compiled run's numbers differ in round-off
        return None
    inf, t = spec.inference, spec.training
    shared = {
        "map": spec.map, "placement": spec.placement.kind, "channels": spec.channels,
        "localizer": [inf.width, inf.blocks, inf.input_transform, inf.layers],
        "iterations": t.iterations, "batch_size": t.batch_size, "device": t.device,
    }
    return hashlib.sha256(json.dumps(shared, sort_keys=True).encode()).hexdigest()[:32]


def partition(specs: Sequence[ExperimentSpec], size: int | None = None, *,
              also: Sequence[Hashable] | None = None) -> list[list[int]]:
    """Indices of ``specs`` in groups that can train as one, in order of first appearance:
    the same group key and, with ``also``, the same ``also[i]`` (a served job's map and
    starting iteration), at most ``size`` a group (None: no bound; a full group opens the
    next); a spec without a key is a group of its own. ``beacon-worker run`` groups a
    sweep's points with it, ``beacon-worker serve`` the jobs of one claim."""
    if size is not None and size < 1:
        raise ValueError("group size must be at least 1")
    if also is not None and len(also) != len(specs):
        raise ValueError("one 'also' value per spec")
    groups: list[list[int]] = []
    open_group: dict[Hashable, list[int]] = {}
    for i, spec in enumerate(specs):
        key = group_key(spec)
        if key is None:
            groups.append([i])
            continue
        shared = key if also is None else (key, also[i])
        current = open_group.get(shared)
        if current is None or (size is not None and len(current) >= size):
            current = []
            open_group[shared] = current
            groups.append(current)
        current.append(i)
    return groups


# what does not change what a run computes (or only its round-off and speed): never a reason
# to set two runs apart on the leaderboard
NOT_CONFIG = ("name", "seed", "training.device", "training.compile", "training.log_every", "training.snapshot_every",
              "training.checkpoint_every")


def _flat(value, prefix: str = "") -> dict[str, object]:
    if isinstance(value, dict):
        out: dict[str, object] = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: value}


def config_settings(spec: dict) -> dict[str, object]:
    """A normalised spec (``ExperimentSpec.model_dump(mode="json")``) as dotted settings,
    without the ones that do not change what a run computes (``NOT_CONFIG``)."""
    return {k: v for k, v in _flat(spec).items() if k not in NOT_CONFIG}


def config_key(spec: dict) -> str:
    """32 hex digits shared by exactly the runs of one configuration: the whole normalised
    spec but its seed, name and ``NOT_CONFIG`` (the leaderboard's row: runs that differ in
    any other setting, ``--set training.iterations`` included, are never averaged)."""
    canonical = json.dumps(config_settings(spec), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:32]


def distinguishing_settings(spec: dict) -> dict[str, object]:
    """The settings of a normalised spec that differ from its preset's defaults (what a
    leaderboard row or a run's list says it is, beyond map, channels and method)."""
    defaults = config_settings(parse_spec({"preset": spec.get("preset", "quick"), "kind": spec.get("kind")})
                               .model_dump(mode="json"))
    return {k: v for k, v in config_settings(spec).items() if defaults.get(k, object()) != v}


KEEP_IN_COMPACT = ("preset", "kind", "map", "seed", "name", "channels")


def compact_spec(spec: dict) -> dict:
    """A normalised spec as a person would write it: its preset, kind, map, seed, name and
    channels, and every setting that differs from the preset's defaults, nested again (what
    "run again with changes" starts from). ``parse_spec`` of it gives the spec back."""
    defaults = _flat(parse_spec({"preset": spec.get("preset", "quick"), "kind": spec.get("kind")})
                     .model_dump(mode="json"))
    out: dict = {}
    for key, value in _flat(spec).items():
        if key in KEEP_IN_COMPACT or defaults.get(key, object()) != value:
            node = out
            *parents, leaf = key.split(".")
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
    return out
