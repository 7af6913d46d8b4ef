"""propagation: {fit: ...}: a localization spec's simulator constants from a survey's fit."""

from __future__ import annotations

import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.experiments import run_experiment
from beaconlib.grouping import group_key
from beaconlib.results import validate_result
from beaconlib.specs import parse_spec
from beaconlib.survey.csv_format import write_survey
from beaconlib.survey.fit import fit_path_loss, rf_model
from beaconlib.survey.simulate import fitted_spec
from tests.beaconlib.survey.conftest import synthetic_survey


def localization(fit: dict, **propagation) -> dict:
    return {"preset": "smoke", "map": "synthetic", "placement": {"kind": "fixed", "layout": "grid", "count": 6},
            "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.5, "fingerprint_draws": 1, "ks": [1, 5]}},
            "training": {"lattice_step": 0.1}, "evaluation": {"step": 0.5, "offset": 0.25, "draws": 2},
            "propagation": {"fit": fit, **propagation}}


def test_the_fitted_constants_go_into_the_spec_and_given_ones_win(survey_plan):
    survey = synthetic_survey(0, points=300, plan=survey_plan)
    spec = parse_spec(localization({"dataset": "given", "groups": ["day1"]}, noise_std=0.5))
    fitted, fit = fitted_spec(spec, survey_plan, survey)
    expected = rf_model(fit_path_loss(survey.subset(survey.group == "day1"), survey_plan)).params()
    p = fitted.propagation
    assert (p.p0, p.zeta, p.beta, p.dmin) == pytest.approx((expected["p0"], expected["zeta"], expected["beta"], 1.0))
    assert p.noise_std == 0.5 and fit.readings > 0
    assert parse_spec(fitted.model_dump(mode="json")).propagation.p0 == p.p0  # the stored spec re-validates
    assert group_key(parse_spec(localization({"dataset": "x"}) | {"inference": {"kind": "learned"}})) is None


def test_bad_fits_name_their_field(survey_plan):
    survey = synthetic_survey(0, points=50)
    with pytest.raises(BeaconLabError) as err:
        fitted_spec(parse_spec(localization({"dataset": "x", "groups": ["day7"]})), survey_plan, survey)
    assert err.value.field == "propagation.fit.groups"
    with pytest.raises(BeaconLabError) as err:
        fitted_spec(parse_spec(localization({"dataset": 3})), survey_plan)
    assert err.value.field == "propagation.fit.dataset"


def test_a_localization_run_on_the_fitted_simulator(tmp_path, survey_plan):
    write_survey(synthetic_survey(1, points=200, plan=survey_plan), tmp_path / "points.csv",
                 tmp_path / "transmitters.csv")
    result = run_experiment(parse_spec(localization({"dataset": str(tmp_path)})), plan=survey_plan)
    validate_result(result)
    assert result["spec"]["propagation"]["zeta"] == pytest.approx(2.2, abs=0.2)
    assert result["metrics"]["propagation_fit_rms_db"] == pytest.approx(3.0, rel=0.15)
