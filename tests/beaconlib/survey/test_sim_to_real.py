"""Sim-to-real: the scaled simulator gives the fit's powers, and the seed-000 localizer
trained on it places real (here: synthetic) points far better than a guess."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.sim.geometry import as_tensor64
from beaconlib.sim.maps import FloorPlan
from beaconlib.specs import parse_spec
from beaconlib.survey.fit import fit_path_loss, model_power, reference_dbm, rf_model
from beaconlib.survey.metrics import point_errors
from beaconlib.survey.sim_to_real import floor_models, frame, scaled_model, sim_to_real
from tests.beaconlib.survey.conftest import (
    FLOOR_HEIGHT,
    TRANSMITTERS,
    multi_floor_survey,
    synthetic_survey,
)


def test_the_unit_frame_changes_no_power(survey_plan):
    fit = fit_path_loss(synthetic_survey(0, plan=survey_plan), survey_plan)
    unit, origin, s = frame(synthetic_survey(0), survey_plan)
    assert s == 20.0 and unit.width == 1.0 and len(unit.walls) == len(survey_plan.walls)
    xy = np.array([[3.0, 4.0], [15.0, 12.0]])
    rf = scaled_model(rf_model(fit), s)
    amps = rf.amplitudes(unit, torch.as_tensor((xy - origin) / s), as_tensor64((TRANSMITTERS - origin) / s))
    assert np.allclose(amps.double().numpy() ** 2, model_power(fit.predict_dbm(xy), reference_dbm(fit)), rtol=1e-4)


def test_without_a_plan_the_frame_covers_the_survey():
    survey = synthetic_survey(0, points=50)
    unit, origin, s = frame(survey, None)
    inside = (survey.xy - origin) / s
    assert len(unit.walls) == 0 and (inside >= 0).all() and (inside <= [unit.width, unit.height]).all()


def _spec(iterations: int):
    return parse_spec({"kind": "survey", "preset": "smoke", "training": {"iterations": iterations, "device": "cpu"},
                       "survey": {"dataset": "x", "split": {"train": ["day1"], "test": ["day2"]},
                                  "methods": ["sim-to-real"]}})


def test_a_per_transmitter_fit_is_refused(survey_plan):
    fit = fit_path_loss(synthetic_survey(0, points=200, plan=survey_plan), survey_plan, shared=False)
    with pytest.raises(BeaconLabError) as err:
        sim_to_real(_spec(1), fit, synthetic_survey(0, points=200), synthetic_survey(1, points=10), survey_plan)
    assert err.value.field == "fit.shared"


@pytest.mark.slow
def test_the_localizer_trained_on_the_fitted_simulator_beats_a_guess(survey_plan):
    train = synthetic_survey(10, points=400, plan=survey_plan)
    test = synthetic_survey(11, points=150, plan=survey_plan)
    fit = fit_path_loss(train, survey_plan)
    estimates, metrics, history = sim_to_real(_spec(300), fit, train, test, survey_plan)
    guess = point_errors(np.tile(train.xy.mean(0), (len(test), 1)), test.xy).mean()
    assert point_errors(estimates, test.xy).mean() < 0.6 * guess
    assert metrics["sim_to_real_iterations"] == 300 and history["iteration"][-1] == 300


def test_the_run_hears_metrics_and_checkpoints_but_no_unit_frame_snapshots(survey_plan):
    train = synthetic_survey(10, points=200, plan=survey_plan)
    fit = fit_path_loss(train, survey_plan)
    heard = []
    spec = parse_spec({**_spec(20).model_dump(mode="json"), "training": {
        **_spec(20).training.model_dump(mode="json"), "snapshot_every": 5, "checkpoint_every": 10, "log_every": 5}})
    sim_to_real(spec, fit, train, synthetic_survey(11, points=20), survey_plan,
                callback=lambda kind, it, payload: heard.append(kind))
    assert "metrics" in heard and "checkpoint" in heard and "snapshot" not in heard


def test_a_plan_drawn_far_from_its_origin_is_framed_at_the_building(survey_plan):
    """A plan in metres with the building at (900, 700): the frame is the building's walls
    and the training part, not the empty square from (0, 0)."""
    offset = np.array([900.0, 700.0])
    far = FloorPlan(name="far", width=1000.0, height=800.0, walls=survey_plan.walls + np.tile(offset, 2),
                    sites=survey_plan.sites + offset)
    train = synthetic_survey(0, points=80)
    train = replace(train, xy=train.xy + offset, transmitter_xy=train.transmitter_xy + offset)
    unit, origin, s = frame(train, far)
    assert (origin >= offset - 1.0).all() and (origin <= offset).all()  # the walls, or 1 m around the survey
    assert 20.0 <= s <= 22.0 and len(unit.walls) == len(far.walls)
    assert np.allclose(unit.walls * s + np.tile(origin, 2), far.walls)


# -- floors (issue 26, finding 2): the simulator of each floor has the fit's floor term -------
def test_each_floors_simulator_gives_the_fits_powers_across_floors():
    """A receiver on floor f (at that floor's median training height) hears every
    transmitter as the fit predicts: F dB weaker per floor crossed, over the 3-D distance.
    Without the floor term the other floors' transmitters would be 15-30 dB too strong."""
    train = multi_floor_survey(0, points=150)
    fit = fit_path_loss(train)
    unit, origin, s = frame(train, None)
    rf = scaled_model(rf_model(fit), s)
    assert rf.floor_db == pytest.approx(fit.floor_db) and 14.0 < fit.floor_db < 16.0
    xy = np.array([[4.0, 9.0], [15.0, 6.0], [10.0, 2.0]])
    models = floor_models(fit, train, np.array([0.0, 1.0, 2.0]), s)
    assert sorted(models) == [0.0, 1.0, 2.0]
    points = torch.as_tensor((xy - origin) / s)
    sites = as_tensor64((fit.transmitter_xy - origin) / s)
    no_walls = torch.zeros((len(xy), len(sites)))
    for f, (crossed, vertical) in models.items():
        z = np.full(len(xy), float(np.median(train.z[train.floor == f])))
        assert z[0] == pytest.approx(f * FLOOR_HEIGHT + 1.0)
        expected = model_power(fit.predict_dbm(xy, z, np.full(len(xy), f)), reference_dbm(fit))
        amps = rf.amplitudes_from(points, sites, no_walls, torch.as_tensor(crossed), torch.as_tensor(vertical))
        assert np.allclose(amps.double().numpy() ** 2, expected, rtol=1e-4)
        one_floor = rf.amplitudes_from(points, sites, no_walls, None, torch.as_tensor(vertical))
        assert np.allclose(10 * np.log10((one_floor / amps).double().numpy() ** 2), fit.floor_db * crossed, atol=1e-3)
    assert floor_models(fit_path_loss(replace(train, floor=None)), train, np.array([0.0]), s) is None


def test_on_several_floors_a_localizer_per_floor_and_a_stop_resumes_to_the_same_estimates():
    train, test = multi_floor_survey(1, points=60, groups=("day1",)), multi_floor_survey(2, points=8, groups=("day2",))
    fit = fit_path_loss(train)
    spec = parse_spec({**_spec(20).model_dump(mode="json"), "training": {
        **_spec(20).training.model_dump(mode="json"), "checkpoint_every": 10, "log_every": 10}})
    torch.set_num_threads(1)
    whole, metrics, _ = sim_to_real(spec, fit, train, test, None, floor=test.floor)
    assert metrics["sim_to_real_floors"] == 3 and np.isfinite(whole).all()
    one_floor, _, _ = sim_to_real(spec, fit, train, test, None)  # no floors given: one localizer
    assert not np.allclose(one_floor, whole)
    seen = []

    def stop_in_the_second_floor(kind, iteration, payload):
        if kind == "checkpoint":
            seen.append(payload["floor"])
            return len(seen) == 2  # floor 0's checkpoint at 10, then floor 1's
        return False

    with pytest.raises(Cancelled) as stop:
        sim_to_real(spec, fit, train, test, None, floor=test.floor, callback=stop_in_the_second_floor)
    state = stop.value.state
    assert seen == ["0.0", "1.0"] and list(state["floors_done"]) == ["0.0"] and state["floor"] == "1.0"
    resumed, _, _ = sim_to_real(spec, fit, train, test, None, floor=test.floor, resume=state)
    assert np.array_equal(resumed, whole)
