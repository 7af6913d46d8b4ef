from __future__ import annotations

import json
import time

import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.experiments import RUNNERS, run_experiment, runner_name
from beaconlib.results import validate_result
from beaconlib.specs import parse_spec
from tests.beaconlib.conftest import small_plan

FIXED = {"kind": "fixed"}


def test_run_experiment_refuses_what_check_runnable_refuses_before_any_work():
    spec = parse_spec({"placement": {**FIXED, "layout": "nbp:../../etc/passwd"}, "inference": {"kind": "knn"}})
    started = time.process_time()  # CPU time: no map is loaded, no lattice built
    with pytest.raises(BeaconLabError) as info:
        run_experiment(spec)
    assert info.value.field == "placement.layout" and time.process_time() - started < 2


@pytest.mark.parametrize("spec, name", [
    ({}, "nbp"),
    ({"placement": {**FIXED, "layout": "grid", "count": 9}}, "nbp"),
    ({"placement": {**FIXED, "layout": "grid", "count": 9}, "inference": {"kind": "knn"}}, "baselines"),
    ({"placement": {**FIXED, "layout": "grid", "count": 8}, "inference": {"kind": "ranging"}}, "baselines"),
    ({"kind": "beacon-selection"}, "selection"),
    ({"kind": "network-localization"}, "network"),
])
def test_every_kind_of_spec_has_a_registered_runner(spec, name):
    assert runner_name(parse_spec(spec)) == name and name in RUNNERS


def test_run_experiment_returns_the_result_document_with_the_runners_device():
    doc = run_experiment(parse_spec({"preset": "smoke", "training": {"iterations": 20},
                                     "evaluation": {"step": 0.1, "offset": 0.05, "draws": 1}}),
                         plan=small_plan())  # map1's size, a tenth of its walls
    assert not [k for k in doc if k.startswith("_")]
    assert validate_result(doc).kind == "localization"
    assert doc["environment"]["device"] == "cpu" and doc["environment"]["seed"] == 0
    assert json.loads(json.dumps(doc, allow_nan=False)) == doc  # JSON as it is: no numpy, no NaN
