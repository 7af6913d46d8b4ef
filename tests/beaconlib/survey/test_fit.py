"""The path-loss fit on synthetic surveys drawn from known parameters: its 95 % intervals
hold the truth, Huber resists outliers that pull plain least squares off, per-transmitter
parameters come back, and the RF model of a fit reproduces its dBm."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from beaconlib.errors import BeaconLabError
from beaconlib.sim.geometry import as_tensor64
from beaconlib.sim.maps import from_dict
from beaconlib.survey.fit import fit_path_loss, model_power, reference_dbm, rf_model
from tests.beaconlib.survey.conftest import (
    FLOOR_TRUE,
    TRANSMITTERS,
    TRUE,
    multi_floor_survey,
    synthetic_plan,
    synthetic_survey,
)

SEEDS = range(20)


def _value(fit, name, transmitter=None):
    return next(p for p in fit.parameters if p[0] == name and p[1] == transmitter)


def test_the_intervals_hold_the_true_parameters_over_20_seeds():
    plan = synthetic_plan()
    covered = {"p0_dbm": 0, "n": 0, "wall_db": 0}
    for seed in SEEDS:
        fit = fit_path_loss(synthetic_survey(seed, outliers=0.02), plan)
        for name in covered:
            _, _, value, lo, hi = _value(fit, name)
            covered[name] += lo <= TRUE[name] <= hi
            assert hi - lo < 3.0  # informative, not a wide-open interval
    assert all(c >= 18 for c in covered.values()), covered  # 95 % nominal: 19 of 20 expected


def test_the_robust_sigma_and_rms_are_the_noise():
    fit = fit_path_loss(synthetic_survey(1, points=600), synthetic_plan())
    assert fit.sigma_db == pytest.approx(TRUE["sigma_db"], rel=0.1)
    assert fit.rms_db == pytest.approx(TRUE["sigma_db"], rel=0.1)
    assert set(fit.rms_db_per_transmitter) == {f"tx{i}" for i in range(len(TRANSMITTERS))}
    assert fit.readings == int(np.isfinite(synthetic_survey(1, points=600).rssi).sum())


def test_huber_beats_least_squares_with_outliers():
    plan = synthetic_plan()
    huber, plain = [], []
    for seed in range(8):
        survey = synthetic_survey(seed, outliers=0.1, one_sided=True, outlier_db=25.0)
        for loss, out in (("huber", huber), ("linear", plain)):
            fit = fit_path_loss(survey, plan, loss=loss)
            out.append(abs(fit.p0_dbm[0] - TRUE["p0_dbm"]) + 10 * abs(fit.n[0] - TRUE["n"]))
    assert np.mean(huber) < 0.5 * np.mean(plain), (np.mean(huber), np.mean(plain))


def test_a_per_transmitter_fit_recovers_each_transmitter():
    p0 = np.array([-40.0, -45.0, -50.0, -42.0, -48.0, -44.0])
    n = np.array([2.0, 2.5, 1.8, 2.2, 3.0, 2.4])
    survey = synthetic_survey(3, points=800, per_transmitter={"p0_dbm": p0, "n": n}, missing=0.0)
    fit = fit_path_loss(survey, synthetic_plan(), shared=False)
    inside = [lo <= p0[t] <= hi for t in range(6) for _, _, _, lo, hi in [_value(fit, "p0_dbm", f"tx{t}")]]
    assert sum(inside) >= 5
    assert np.abs(fit.n - n).max() < 0.4
    _, _, w, lo, hi = _value(fit, "wall_db")
    assert lo <= TRUE["wall_db"] <= hi


def test_without_a_plan_no_wall_term_and_predictions_match_the_formula():
    survey = synthetic_survey(4, true={"wall_db": 0.0})
    fit = fit_path_loss(survey)
    assert fit.wall_db is None and {p[0] for p in fit.parameters} == {"p0_dbm", "n"}
    xy = np.array([[5.0, 5.0], [15.0, 2.0]])
    d = np.maximum(np.linalg.norm(xy[:, None] - TRANSMITTERS[None], axis=-1), 1.0)
    assert np.allclose(fit.predict_dbm(xy), fit.p0_dbm[0] - 10 * fit.n[0] * np.log10(d))


def test_the_residual_map_is_a_grid_of_signed_means():
    fit = fit_path_loss(synthetic_survey(5), synthetic_plan())
    grid = fit.residual_map
    assert len(grid["values"]) == len(grid["y"]) and all(len(r) == len(grid["x"]) for r in grid["values"])
    values = np.array([v for row in grid["values"] for v in row if v is not None])
    assert (values < 0).any() and (values > 0).any() and abs(values.mean()) < 1.5


def test_bad_options_name_their_field():
    survey = synthetic_survey(0, points=30)
    with pytest.raises(BeaconLabError) as err:
        fit_path_loss(survey, loss="cauchy")
    assert err.value.field == "fit.loss"
    with pytest.raises(BeaconLabError) as err:
        rf_model(fit_path_loss(survey, synthetic_plan(), shared=False))
    assert err.value.field == "fit.shared"


def test_the_rf_model_of_a_fit_gives_its_dbm_in_model_power():
    plan = synthetic_plan()
    fit = fit_path_loss(synthetic_survey(6), plan)
    rf = rf_model(fit)
    assert rf.zeta == pytest.approx(fit.n[0]) and rf.beta == pytest.approx(10 ** (-fit.wall_db / 10))
    xy = np.array([[3.0, 4.0], [15.0, 12.0], [9.0, 2.0]])
    amplitudes = rf.amplitudes(plan, torch.as_tensor(xy), as_tensor64(TRANSMITTERS)).double().numpy()
    expected = model_power(fit.predict_dbm(xy), reference_dbm(fit))
    assert np.allclose(amplitudes**2, expected, rtol=1e-4)
    assert model_power(np.array([np.nan, reference_dbm(fit) + 3]), reference_dbm(fit)).tolist() == [0.0, 1.0]


# -- what the readings cannot tell (issue 26, findings 4 and 5) -------------------------------
def test_a_transmitter_never_heard_is_left_out_of_a_per_transmitter_fit_with_a_warning():
    survey = synthetic_survey(3, points=400)
    rssi = survey.rssi.copy()
    rssi[:, 2] = np.nan  # tx2 is dead
    rssi[:-2, 4] = np.nan  # tx4 heard twice: too few for its own P0 and n
    fit = fit_path_loss(replace(survey, rssi=rssi), synthetic_plan(), shared=False)
    assert (
        fit.dropped == ("tx2", "tx4") and np.isnan(fit.p0_dbm[[2, 4]]).all() and np.isfinite(fit.n[[0, 1, 3, 5]]).all()
    )
    assert _value(fit, "p0_dbm", "tx2")[2:] == (None, None, None) and _value(fit, "n", "tx0")[2] is not None
    assert any("'tx2'" in w and "never heard" in w for w in fit.warnings)
    assert any("'tx4'" in w and "2 reading(s)" in w for w in fit.warnings)
    doc = fit.to_dict()
    assert doc["dropped"] == ["tx2", "tx4"] and [p["identifiable"] for p in doc["parameters"]].count(False) == 4
    assert np.isnan(fit.predict_dbm(np.array([[5.0, 5.0]]))[0, 2])


def test_a_wall_term_no_reading_informs_is_not_identifiable():
    survey = synthetic_survey(4, true={"wall_db": 0.0})
    corner = from_dict({"name": "corner", "width": 20.0, "height": 15.0, "walls": [[19.9, 14.9, 20.0, 14.95]],
                        "sites": [[1.0, 1.0]]})
    fit = fit_path_loss(survey, corner)
    assert fit.wall_db is None and fit.unidentified == ("wall_db",)
    assert _value(fit, "wall_db") == ("wall_db", None, None, None, None)
    assert any("wall_db is not identifiable: no reading crosses a wall" in w for w in fit.warnings)
    # every reading crosses one wall: the intercept takes it
    box = from_dict({"name": "box", "width": 40.0, "height": 15.0, "walls": [[19.95, 0.0, 19.95, 15.0]],
                     "sites": [[1.0, 1.0]]})
    far = replace(survey, transmitter_xy=survey.transmitter_xy + [20.5, 0.0])
    assert fit_path_loss(far, box).unidentified == ("wall_db",)
    assert _value(fit_path_loss(survey, synthetic_plan()), "wall_db")[2] is not None


# -- floors (issue 26, finding 2) -------------------------------------------------------------
def test_the_floor_term_is_fitted_with_its_interval_and_the_fit_is_reported_per_floor():
    survey = multi_floor_survey(0, points=200)
    fit = fit_path_loss(survey)
    _, _, f, lo, hi = _value(fit, "floor_db")
    assert lo <= FLOOR_TRUE["floor_db"] <= hi and hi - lo < 2.0 and fit.floor_db == f
    assert abs(fit.n[0] - FLOOR_TRUE["n"]) < 0.15 and fit.rms_db == pytest.approx(FLOOR_TRUE["sigma_db"], rel=0.15)
    assert set(fit.per_floor) == {"0", "1", "2"}
    assert all(0 < v["other_floor_share"] < 1 and v["rms_db"] < 4.0 for v in fit.per_floor.values())
    flat = fit_path_loss(replace(survey, floor=None))  # floors ignored: the floor's loss is left in the residual
    assert flat.floor_db is None and flat.rms_db > 2 * fit.rms_db
    per_tx = fit_path_loss(survey, shared=False)
    assert _value(per_tx, "floor_db")[3] <= FLOOR_TRUE["floor_db"] <= _value(per_tx, "floor_db")[4]


def test_a_floor_without_transmitters_is_warned_of_and_one_floor_cannot_tell_f():
    fit = fit_path_loss(multi_floor_survey(1, points=100, empty=(2,)))
    assert any("floor 2 has training points but no transmitter" in w for w in fit.warnings)
    one = multi_floor_survey(2, points=100, floors=1)
    assert fit_path_loss(one).unidentified == ("floor_db",)
