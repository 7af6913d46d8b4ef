from __future__ import annotations

import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.experiments import run_experiment
from beaconlib.specs import parse_spec


@pytest.mark.parametrize("inference", [{"kind": "knn", "knn": {"fingerprint_step": 0.04}},
                                       {"kind": "kernel-svm", "svm": {"samples": 300, "discs_per_side": 4}},
                                       {"kind": "ranging", "ranging": {"samples": 300}}])
def test_every_baseline_runs_from_a_spec(inference):
    layout = {"kind": "fixed", "layout": "perimeter", "count": 8}
    spec = parse_spec({"preset": "smoke", "placement": layout, "inference": inference})
    result = run_experiment(spec)
    m = result["metrics"]
    assert 0 < m["rmse"] < 0.5 and m["num_beacons"] == 8
    assert {"mean_error", "median_error", "p75_error", "p90_error", "max_error"} <= set(m)
    if inference["kind"] == "knn":
        assert m["best_k"] in (1, 5, 10, 20) and result["history"]["k"] == [1, 5, 10, 20]


@pytest.mark.parametrize("knn,too_many", [({"fingerprint_step": 0.0006, "fingerprint_draws": 100}, "fingerprint_draws"),
                                           ({"fingerprint_step": 0.001, "validation_draws": 100}, "validation_draws")])
def test_a_fingerprint_database_too_large_is_refused_by_name(knn, too_many):
    spec = parse_spec({"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                       "inference": {"kind": "knn", "knn": knn}})
    with pytest.raises(BeaconLabError, match="inference.knn") as info:
        run_experiment(spec)
    assert "fingerprints" in str(info.value) and too_many in str(info.value)
