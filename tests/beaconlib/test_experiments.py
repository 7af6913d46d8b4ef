from __future__ import annotations

import time

import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec

FIXED = {"kind": "fixed"}


def test_run_experiment_refuses_what_check_runnable_refuses_before_any_work():
    spec = parse_spec({"placement": {**FIXED, "layout": "nbp:../../etc/passwd"}, "inference": {"kind": "knn"}})
    started = time.perf_counter()
    with pytest.raises(BeaconLabError) as info:
        run_experiment(spec)
    assert info.value.field == "placement.layout" and time.perf_counter() - started < 2
