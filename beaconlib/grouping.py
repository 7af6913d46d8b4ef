"""Which runs can train as one model (``beaconlib.nbp.group``): a learned localizer on the
same map, kind, channels, localizer architecture, iteration count, batch size and device.
They may differ in everything else (seed, regulariser, learning rates, schedules, fixed
layouts, propagation, evaluation). The service stores the key with each job at submit and a
claim with ``max_jobs`` hands out queued jobs of one key together; ``beacon-worker run``
groups a sweep's points by it."""

from __future__ import annotations

import hashlib
import json

from beaconlib.specs import ExperimentSpec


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


def partition(specs: list[ExperimentSpec], size: int) -> list[list[int]]:
    """Indices of ``specs`` in groups of at most ``size`` that share a key, in order of first
    appearance; a spec without a key is a group of its own."""
    if size < 1:
        raise ValueError("group size must be at least 1")
    groups: list[list[int]] = []
    open_group: dict[str, list[int]] = {}
    for i, spec in enumerate(specs):
        key = group_key(spec)
        if key is None:
            groups.append([i])
            continue
        current = open_group.get(key)
        if current is None or len(current) >= size:
            current = []
            open_group[key] = current
            groups.append(current)
        current.append(i)
    return groups
