"""Run an experiment spec end to end and return the common result structure:

``{"kind", "spec", "metrics", "placement", "error_map", "history", "curve"?, "estimates"?,
"timing", "environment"}`` — the same for every method, so all of them compare."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable

import numpy as np
import sklearn
import torch

import beaconlib
from beaconlib.errors import Cancelled
from beaconlib.localization import run_localization
from beaconlib.maps import FloorPlan, load_map
from beaconlib.network import run_network
from beaconlib.runnable import check_runnable, needs_map
from beaconlib.selection_study import run_selection
from beaconlib.specs import ExperimentSpec

__all__ = ["Callback", "Cancelled", "environment", "run_experiment"]

Callback = Callable[[str, int, dict], bool | None]


def environment(device: str, seed: int) -> dict:
    return {
        "versions": {
            "beaconlib": beaconlib.__version__,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "scikit-learn": sklearn.__version__,
        },
        "device": device,
        "seed": seed,
    }


def run_experiment(
    spec: ExperimentSpec,
    *,
    plan: FloorPlan | None = None,
    callback: Callback | None = None,
    resume: dict | None = None,
    device: str | None = None,
) -> dict:
    """Run ``spec``; ``plan`` overrides ``spec.map`` (e.g. a map fetched from the service),
    ``resume`` is a training state from a checkpoint callback."""
    started = time.perf_counter()
    if plan is None and needs_map(spec):
        plan = load_map(spec.map)
    check_runnable(spec, plan)  # the service's check at submit: refused here too, before any work
    if spec.kind == "localization":
        result = run_localization(spec, plan, callback=callback, resume=resume, device=device)
    elif spec.kind == "beacon-selection":
        result = run_selection(spec, plan, callback=callback)
    elif spec.kind == "network-localization":
        result = run_network(spec, callback=callback)
    else:  # pragma: no cover - the Literal rejects this first
        raise ValueError(f"unknown kind {spec.kind!r}")
    result.setdefault("history", {})
    result["timing"] = {**result.get("timing", {}), "total_seconds": time.perf_counter() - started}
    result["kind"] = spec.kind
    result["spec"] = spec.model_dump(mode="json")
    result.setdefault("environment", environment(result.pop("_device", "cpu"), spec.seed))
    return result
