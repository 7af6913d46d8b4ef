from __future__ import annotations

from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec


def test_fig3_study_from_a_spec():
    spec = parse_spec({"kind": "beacon-selection", "selection": {"trials": 40, "c_max": 6}})
    result = run_experiment(spec)
    curve = result["curve"]
    assert curve["c"] == [3, 4, 5, 6]
    assert curve["global-crlb"] == [1.0] * 4
    for alg in ("global-nearest", "local-nearest", "local-crlb"):
        assert all(r >= 1.0 - 1e-12 for r in curve[alg])
    assert result["metrics"]["mean_beacons_in_range"] == 14
    again = run_experiment(spec)
    assert again["curve"] == curve
