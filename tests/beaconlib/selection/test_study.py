from __future__ import annotations

import numpy as np
import pytest

from beaconlib.experiments import run_experiment
from beaconlib.results import validate_result
from beaconlib.selection.crlb import rss_constant
from beaconlib.selection.study import (
    BOOTSTRAP_STREAM,
    RF_MAP,
    bootstrap_ratios,
    fig3_curve,
    fig3_study,
)
from beaconlib.specs import parse_spec

ALGS = ("global-crlb", "global-nearest", "local-nearest", "local-crlb")


def test_fig3_study_from_a_spec():
    spec = parse_spec({"kind": "beacon-selection", "selection": {"trials": 40, "c_max": 6}})
    assert spec.selection.tdma == "slot"
    result = run_experiment(spec)
    validate_result(result)
    curve = result["curve"]
    assert curve["c"] == [3, 4, 5, 6]
    assert curve["global-crlb"] == [1.0] * 4
    for suffix in ("median", "ci_low", "ci_high"):
        assert curve[f"global-crlb_{suffix}"] == pytest.approx([1.0] * 4)
    for alg in ("global-nearest", "local-nearest", "local-crlb"):
        assert all(r >= 1.0 - 1e-12 for r in curve[alg])
        assert all(r >= 1.0 - 1e-12 for r in curve[f"{alg}_median"])
        assert all(1.0 - 1e-12 <= lo <= hi for lo, hi in zip(curve[f"{alg}_ci_low"], curve[f"{alg}_ci_high"],
                                                            strict=True))
    assert curve["trials_per_c"] == [40] * 4
    assert result["metrics"]["mean_beacons_in_range"] == 14
    again = run_experiment(spec)
    assert again["curve"] == curve


def test_fig3_spec_options_tdma_and_bootstrap():
    base = {"trials": 60, "c_max": 5}
    slot = run_experiment(parse_spec({"kind": "beacon-selection", "selection": base}))["curve"]
    cycle = run_experiment(parse_spec({"kind": "beacon-selection", "selection": {**base, "tdma": "cycle"}}))
    validate_result(cycle)
    assert cycle["spec"]["selection"]["tdma"] == "cycle"
    assert cycle["curve"]["local-crlb"] != slot["local-crlb"]
    bare = run_experiment(parse_spec({"kind": "beacon-selection", "selection": {**base, "bootstrap": 0}}))["curve"]
    assert not any(k.endswith(("_ci_low", "_ci_high")) for k in bare)
    assert bare["local-crlb"] == slot["local-crlb"]  # the bootstrap has its own random stream
    with pytest.raises(ValueError):
        parse_spec({"kind": "beacon-selection", "selection": {"tdma": "frame"}})


def test_bootstrap_resamples_trials_with_replacement_paired_across_algorithms():
    rng = np.random.default_rng(0)
    trials, k = 50, 3
    optimum = rng.uniform(1, 2, (trials, k))
    optimum[:5, 2] = np.nan  # trials without a subset of that size
    values = {"x": optimum * rng.uniform(1, 3, (trials, k)), "y": optimum * 2.0}
    reps = bootstrap_ratios(optimum, values, 4, np.random.default_rng(9))
    draws = np.random.default_rng(9).integers(0, trials, size=(4, trials))
    for b in range(4):
        idx = draws[b]
        for j in range(k):
            expect = np.nansum(values["x"][idx, j]) / np.nansum(optimum[idx, j])
            assert reps[b, 0, j] == pytest.approx(expect, rel=1e-12)
    assert reps[:, 1] == pytest.approx(np.full((4, k), 2.0))


def test_pooled_per_trial_values_give_the_runs_curve():
    """``per_trial`` keeps every trial's CRLBs; ``fig3_curve`` over them (with the run's
    bootstrap stream) is the run's curve, so runs of several seeds can be pooled."""
    kwargs = dict(nodes=41, r_tx=100.0, trials=30, c_min=3, c_max=5, algorithms=list(ALGS), a=rss_constant(),
                  bootstrap=200)
    out = fig3_study(seed=3, per_trial=True, **kwargs)
    per = out["per_trial"]
    assert per["optimum"].shape == (30, 3)
    values = {alg: per[f"crlb_{alg}"] for alg in ALGS}
    again = fig3_curve(per["c"], per["optimum"], values, resamples=200,
                       rng=np.random.default_rng((3, BOOTSTRAP_STREAM)))
    assert again == out["curve"]
    ratio = values["local-crlb"] / per["optimum"]
    assert out["curve"]["local-crlb_median"] == pytest.approx(np.median(ratio, 0).tolist())
    assert out["curve"]["local-crlb"] == pytest.approx((values["local-crlb"].sum(0) / per["optimum"].sum(0)).tolist())


def test_fig3_without_a_fixed_beacon_count_leaves_small_deployments_out_of_large_c():
    out = fig3_study(nodes=12, r_tx=100.0, trials=80, c_min=3, c_max=6, algorithms=list(ALGS), a=rss_constant(),
                     seed=1, beacons_in_range=None, bootstrap=50)
    curve = out["curve"]
    assert len(curve["trials_per_c"]) == len(curve["c"]) == len(curve["local-crlb_ci_high"])
    assert curve["trials_per_c"] == sorted(curve["trials_per_c"], reverse=True)
    assert curve["global-crlb"] == pytest.approx([1.0] * len(curve["c"]))


def test_the_floorplan_study_adds_the_bound_of_the_maps_rf_model():
    doc = run_experiment(parse_spec({"kind": "beacon-selection", "map": "map3",
                                     "selection": {"study": "floorplan", "grid_step": 0.1},
                                     "placement": {"kind": "fixed", "layout": "grid", "count": 9}}))
    validate_result(doc)
    rf_map = doc["crlb_maps"][RF_MAP]
    assert rf_map["c"] == 9 and rf_map["metric"] == "sqrt_crlb"
    assert doc["metrics"]["mean_sqrt_crlb_rf_model"] > 0
