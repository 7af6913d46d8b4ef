"""Kind ``survey`` end to end on a synthetic survey: the spec validates (errors name the
field), ``run_experiment`` takes a pre-loaded survey or reads a dataset folder, and the
result document passes ``validate_result`` with the fit, per-method metrics and per-point
errors."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.experiments import run_experiment
from beaconlib.results import validate_result
from beaconlib.sim.maps import from_dict
from beaconlib.specs import format_validation_error, parse_spec
from beaconlib.survey.csv_format import write_survey
from beaconlib.survey.fit import fit_path_loss
from beaconlib.survey.metrics import FLOOR_PENALTY_M, point_errors
from beaconlib.survey.metrics import summary as summarise
from beaconlib.survey.run import (
    _method,
    _validation_of,
    estimate_all,
    estimate_floors,
    split_survey,
    thin,
    validated_pick,
)
from beaconlib.survey_spec import DEFAULT_METHODS, METHODS
from tests.beaconlib.survey.conftest import TRUE, multi_floor_survey, synthetic_survey

FAST = {"svm": {"discs_per_side": 5, "samples": 300}, "mlp": {"hidden": [16], "iterations": 200}}


def survey_spec(**survey) -> dict:
    return {"kind": "survey", "seed": 1,
            "survey": {"dataset": "unused", "split": {"by": "group", "train": ["day1"], "test": ["day2"]},
                       **FAST, **survey}}


def test_a_survey_run_gives_a_valid_result(survey_plan):
    survey = synthetic_survey(0, points=300, plan=survey_plan)
    spec = parse_spec({**survey_spec(), "map": "synthetic"})
    result = run_experiment(spec, plan=survey_plan, survey=survey)
    doc = validate_result(result)
    assert doc.kind == "survey" and doc.survey is not None
    assert set(doc.survey.methods) == set(DEFAULT_METHODS) and "gp-fingerprint" in DEFAULT_METHODS
    assert len(doc.survey.test_points.xy) == 150 and len(doc.survey.test_points.errors["ranging"]) == 150
    m = result["metrics"]
    for method in ("knn", "weighted_knn", "kernel_svm", "ranging", "mlp"):
        assert 0 < m[f"{method}_median_error"] <= m[f"{method}_p75_error"] <= m[f"{method}_p95_error"]
        assert m[f"{method}_mean_error"] < 8.0  # the map is 20 x 15 m
    assert m["fit_wall_db_ci_low"] <= TRUE["wall_db"] <= m["fit_wall_db_ci_high"]
    assert doc.survey.fit.residual_map is not None and doc.error_map is not None
    assert spec.method_label == "survey:day1->day2"


def test_a_dataset_folder_is_read_and_a_random_split_holds_out_positions(tmp_path):
    write_survey(synthetic_survey(1, points=120), tmp_path / "points.csv", tmp_path / "transmitters.csv")
    spec = parse_spec({"kind": "survey", "survey": {"dataset": str(tmp_path), "methods": ["knn", "ranging"],
                                                   "split": {"by": "random", "test_fraction": 0.25, "seed": 3}}})
    assert not spec.needs_map and spec.map == "none"
    result = run_experiment(spec)
    validate_result(result)
    assert result["metrics"]["test_points"] == 30 and "fit_wall_db" not in result["metrics"]


def test_a_dataset_id_without_the_survey_is_refused():
    spec = parse_spec({**survey_spec(), "survey": {**survey_spec()["survey"], "dataset": 7}})
    with pytest.raises(BeaconLabError) as err:
        run_experiment(spec)
    assert err.value.field == "survey.dataset" and "service" in err.value.message


def test_unknown_groups_and_missing_folders_name_the_field(tmp_path):
    survey = synthetic_survey(0, points=20)
    spec = parse_spec(survey_spec(split={"by": "group", "train": ["day1"], "test": ["day9"]}))
    with pytest.raises(BeaconLabError) as err:
        split_survey(spec, survey)
    assert err.value.field == "survey.split" and "day9" in err.value.message
    spec = parse_spec(survey_spec(dataset=str(tmp_path / "nowhere")))
    with pytest.raises(BeaconLabError) as err:
        run_experiment(spec)
    assert err.value.field == "survey.dataset"


@pytest.mark.parametrize("change, path", [
    ({"split": {"by": "group", "train": ["a"]}}, "survey.split"),
    ({"split": {"by": "random", "train": ["a"]}}, "survey.split"),
    ({"methods": ["knn", "knn"]}, "survey"),
    ({"methods": ["nearest"]}, "survey.methods.0"),
    ({"format": "csv", "window": 2.0}, "survey"),
    ({"fit": {"loss": "cauchy"}}, "survey.fit.loss"),
    ({"dataset": 0}, "survey.dataset"),
])
def test_bad_survey_specs_name_the_field(change, path):
    with pytest.raises(ValidationError) as err:
        parse_spec({**survey_spec(), "survey": {**survey_spec()["survey"], **change}})
    assert format_validation_error(err.value).startswith(path), format_validation_error(err.value)


def test_a_survey_section_belongs_to_survey_specs_only():
    with pytest.raises(ValidationError):
        parse_spec({"kind": "survey"})
    with pytest.raises(ValidationError):
        parse_spec({"kind": "localization", "survey": survey_spec()["survey"]})


def test_thin_keeps_evenly_spread_samples_per_position():
    survey = synthetic_survey(0, points=4)
    many = survey.subset(np.repeat(np.arange(4), 10))  # 10 windows at each of 4 positions
    kept = thin(many, 3)
    assert len(kept) == 12 and len(np.unique(kept.xy, axis=0)) == 4
    assert len(thin(many, 20)) == 40 and thin(many, None) is many


EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


@pytest.mark.parametrize("name", ["survey_tetam.json", "survey_tetam_tracks.json"])
def test_the_tetam_examples_run_on_the_example_data(name, monkeypatch):
    monkeypatch.chdir(EXAMPLES)  # the examples name their files relative to their own folder
    spec = parse_spec({**json.loads((EXAMPLES / name).read_text()), "survey": {
        **json.loads((EXAMPLES / name).read_text())["survey"], "methods": ["knn", "ranging"]}})
    assert spec.needs_map
    result = run_experiment(spec)
    validate_result(result)
    m = result["metrics"]
    assert m["train_points"] == 1620 and m["test_points"] == (900 if name == "survey_tetam.json" else 698)
    assert m["knn_mean_error"] < 6.0 and m["fit_n"] > 1.0  # a 21 x 18 m floor: a guess is off by 8 m


@pytest.fixture(scope="module")
def survey_document():
    survey = synthetic_survey(2, points=80)
    return json.loads(json.dumps(run_experiment(parse_spec(survey_spec(methods=["knn", "ranging"])), survey=survey)))


@pytest.mark.parametrize("change, path", [
    (lambda s: s["test_points"]["errors"]["knn"].pop(), "survey.test_points"),
    (lambda s: s["test_points"]["errors"]["knn"].__setitem__(0, -1.0), "survey.test_points.errors.knn.0"),
    (lambda s: s["fit"].__setitem__("rms_db", -0.1), "survey.fit.rms_db"),
    (lambda s: s["fit"]["residual_map"]["values"][0].pop(), "survey.fit.residual_map"),
    (lambda s: s["methods"]["knn"].__setitem__("mean", float("nan")), "survey.methods.knn.mean"),
    (lambda s: s.__setitem__("extra", 1), "survey.extra"),
])
def test_forged_survey_sections_are_refused(survey_document, change, path):
    validate_result(survey_document)
    doc = json.loads(json.dumps(survey_document))
    change(doc["survey"])
    with pytest.raises(ValidationError) as err:
        validate_result(doc)
    assert [".".join(map(str, e["loc"])) for e in err.value.errors()] == [path]


# -- a method reads the test positions only to score (issue 26, finding 1) -------------------
def moved(test):
    """``test`` with its true positions moved (readings unchanged): one point far off, the
    rest shifted and mirrored."""
    xy = test.xy[::-1] + np.array([7.0, -3.0])
    xy[0] = [343.0, -250.0]
    return replace(test, xy=xy, z=None if test.z is None else test.z + 5.0,
                   floor=None if test.floor is None else test.floor[::-1])


LEAK_SPEC = {**survey_spec(methods=list(METHODS)), "preset": "smoke",
             "training": {"iterations": 3, "device": "cpu", "log_every": 1}}


@pytest.mark.parametrize("planned", [False, True])
@pytest.mark.parametrize("name", METHODS)
def test_moving_the_test_positions_changes_no_estimate(name, planned, survey_plan):
    plan = survey_plan if planned else None
    survey = synthetic_survey(3, points=160, plan=survey_plan)
    spec = parse_spec({**LEAK_SPEC, "map": "synthetic" if planned else "none"})
    train, test = split_survey(spec, survey)
    fit = fit_path_loss(train, plan)
    torch.set_num_threads(1)
    scheme = _validation_of(spec, train)

    def estimate(part):
        if name == "ensemble":  # the mean of every other method's: all of them run
            return estimate_all(spec, fit, train, part, plan, None, scheme)["ensemble"][0]
        return _method(name, spec, fit, train, part, plan, None, scheme)[0]

    first, second = estimate(test), estimate(moved(test))
    assert np.isfinite(first).all() and np.array_equal(first, second)


def test_a_dead_transmitter_and_an_unidentifiable_wall_term_are_said_in_the_result():
    survey = synthetic_survey(5, points=200, true={"wall_db": 0.0})
    rssi = survey.rssi.copy()
    rssi[:, 1] = np.nan
    corner = from_dict({"name": "corner", "width": 20.0, "height": 15.0, "walls": [[19.9, 14.9, 20.0, 14.95]],
                        "sites": [[1.0, 1.0]]})
    spec = parse_spec({**survey_spec(methods=["knn", "ranging"], fit={"shared": False}), "map": "corner"})
    result = run_experiment(spec, plan=corner, survey=replace(survey, rssi=rssi))
    doc = validate_result(json.loads(json.dumps(result)))
    assert doc.survey.fit.dropped == ["tx1"] and "fit_wall_db" not in result["metrics"]
    wall = next(p for p in doc.survey.fit.parameters if p.name == "wall_db")
    assert (wall.value, wall.ci_low, wall.identifiable) == (None, None, False)
    assert any("'tx1'" in w for w in doc.survey.warnings) and any("wall_db" in w for w in doc.survey.warnings)
    assert result["metrics"]["ranging_mean_error"] < 8.0


def test_a_run_on_several_floors_estimates_the_floor_and_splits_the_error_by_it():
    survey = multi_floor_survey(4, points=160, empty=(2,))
    spec = parse_spec(survey_spec(methods=["knn", "ranging"]))
    result = run_experiment(spec, survey=survey)
    doc = validate_result(json.loads(json.dumps(result)))
    m = result["metrics"]
    assert m["floor_hit_rate"] > 0.85 and doc.survey.validation["floor"].score == "floor_miss_rate"
    for name in ("knn", "ranging"):
        summary = doc.survey.methods[name]
        assert summary["floor_hit_rate"] == m["floor_hit_rate"] and summary["mean_floor_right"] is not None
    assert "fit_floor_db" in m and any("floor 2" in w for w in doc.survey.warnings)
    assert set(doc.survey.fit.per_floor) == {"0", "1", "2"}


def test_moving_the_test_positions_and_floors_changes_no_floor_estimate():
    spec = parse_spec(survey_spec(methods=["ranging"]))
    train, test = split_survey(spec, multi_floor_survey(6, points=80))
    scheme = _validation_of(spec, train)
    first, second = estimate_floors(spec, train, test, scheme)[0], estimate_floors(spec, train, moved(test), scheme)[0]
    assert np.array_equal(first, second) and len(np.unique(first)) == 3
    fit = fit_path_loss(train)
    estimates = [_method("ranging", spec, fit, train, t, None, first)[0] for t in (test, moved(test))]
    assert np.array_equal(*estimates)


def test_a_random_split_always_holds_one_position_out_and_keeps_one():
    survey = synthetic_survey(0, points=40)
    spec = parse_spec(survey_spec(split={"by": "random", "test_fraction": 0.001, "seed": 1}))
    assert [len(part) for part in split_survey(spec, survey)] == [39, 1]  # round(0.04) would hold none out
    spec = parse_spec(survey_spec(split={"by": "random", "test_fraction": 0.999, "seed": 1}))
    with pytest.raises(BeaconLabError) as err:  # one position kept: one training sample, too few
        split_survey(spec, survey)
    assert err.value.field == "survey.split" and "1 training" in err.value.message
    one = survey.subset(np.zeros(40, dtype=int))  # 40 samples at one (group, position)
    with pytest.raises(BeaconLabError) as err:
        split_survey(parse_spec(survey_spec(split={"by": "random"})), one)
    assert err.value.field == "survey.split" and "two or more" in err.value.message


def test_a_spec_without_a_floor_plan_runs_without_one_whatever_plan_it_is_given(survey_plan):
    survey = synthetic_survey(2, points=80, plan=survey_plan)
    spec = parse_spec(survey_spec(methods=["knn", "ranging"]))
    assert (
        run_experiment(spec, plan=survey_plan, survey=survey)["survey"] == run_experiment(spec, survey=survey)["survey"]
    )


# -- the best method is chosen on validation, never on the test points (#36) -----------------
def test_the_pick_is_made_on_validation_and_moving_the_test_points_keeps_it():
    survey = synthetic_survey(3, points=240)
    spec = parse_spec(survey_spec(methods=["knn", "weighted-knn", "ranging"]))
    result = run_experiment(spec, survey=survey)
    doc = validate_result(json.loads(json.dumps(result)))
    pick = doc.survey.pick
    scores = dict(zip(pick.values, pick.scores, strict=True))
    assert pick.chosen == doc.survey.dataset["best_method"] == min(pick.values, key=scores.get)
    assert doc.survey.dataset["best_method_chosen_on"] == "validation"
    # the headline is the pick's test error, whatever the test says of the others
    assert result["metrics"]["best_method_mean_error"] == doc.survey.methods[pick.chosen]["mean"]
    assert result["metrics"]["best_method_p75_error"] == doc.survey.methods[pick.chosen]["p75"]
    train, test = split_survey(spec, survey)
    scheme = _validation_of(spec, train)
    assert validated_pick(spec, train, None, scheme)[0] == pick.chosen
    # the same training part with the test points moved (readings unchanged): the same pick
    worse_test = replace(survey, xy=np.where((survey.group == "day2")[:, None], survey.xy[::-1], survey.xy))
    again = run_experiment(spec, survey=worse_test)
    assert again["survey"]["pick"] == result["survey"]["pick"]


def test_the_validation_matches_what_the_split_asks():
    survey = synthetic_survey(0, points=120, groups=("day1", "day2", "day3"))
    by_group = parse_spec(survey_spec(split={"by": "group", "train": ["day1", "day2"], "test": ["day3"]}))
    train, _ = split_survey(by_group, survey)
    assert _validation_of(by_group, train)["by"] == "group"  # another recording: one held out
    one_group = parse_spec(survey_spec())
    assert _validation_of(one_group, split_survey(one_group, survey)[0])["by"] == "point"
    random = parse_spec(survey_spec(split={"by": "random", "test_fraction": 0.3}))
    assert _validation_of(random, split_survey(random, survey)[0])["by"] == "point"  # test points interleave
    explicit = parse_spec(survey_spec(split={"by": "random", "test_fraction": 0.3}, validation={"by": "block"}))
    assert _validation_of(explicit, split_survey(explicit, survey)[0])["by"] == "block"


def test_a_floor_missed_costs_the_ipin_penalty():
    survey = multi_floor_survey(4, points=160)
    spec = parse_spec(survey_spec(methods=["knn"]))
    summary = run_experiment(spec, survey=survey)["survey"]["methods"]["knn"]
    assert summary["penalised_p75"] >= summary["p75"]
    errors = np.array([1.0, 1.0, 1.0, 1.0])
    scored = summarise(errors, np.array([0, 0, 1, 2]), np.array([0, 0, 0, 0]))
    # penalised: 1, 1, 1 + 15, 1 + 30 m; the P75 lies a quarter of the way from the third to the fourth
    assert scored["p75"] == 1.0 and scored["penalised_p75"] == 1.0 + FLOOR_PENALTY_M * 1.25


def test_the_gp_fingerprint_and_the_ensemble_localize_and_validate():
    survey = synthetic_survey(5, points=240)
    spec = parse_spec(survey_spec(methods=["weighted-knn", "gp-fingerprint", "ranging", "ensemble"]))
    result = run_experiment(spec, survey=survey)
    doc = validate_result(json.loads(json.dumps(result)))
    methods = doc.survey.methods
    guess = float(np.linalg.norm(survey.xy - survey.xy.mean(0), axis=1).mean())
    assert methods["gp-fingerprint"]["mean"] < 0.6 * guess  # far better than answering the centre
    errors = doc.survey.test_points.errors
    # the ensemble is the mean of the other three's estimates: never worse than their worst on the mean
    assert methods["ensemble"]["mean"] <= max(methods[m]["mean"] for m in ("weighted-knn", "gp-fingerprint", "ranging"))
    assert len(errors["ensemble"]) == len(errors["ranging"]) and result["metrics"]["ensemble_of"] == 3
    assert set(doc.survey.pick.values) == {"weighted-knn", "gp-fingerprint", "ranging", "ensemble"}
    with pytest.raises(ValidationError, match="ensemble averages") as caught:
        parse_spec(survey_spec(methods=["knn", "ensemble"]))
    assert caught.value.errors()[0]["loc"] == ("survey", "methods")  # the field named


def test_every_survey_run_stands_beside_chance_and_the_ten_line_reference():
    from sklearn.neighbors import KNeighborsRegressor

    survey = synthetic_survey(6, points=200)
    spec = parse_spec(survey_spec(methods=["knn", "ranging"]))
    result = run_experiment(spec, survey=survey)
    baselines = validate_result(json.loads(json.dumps(result))).survey.baselines
    train, test = split_survey(spec, survey)
    # the reference is these lines, nothing chosen: distance-weighted k = 10, not heard as -105 dBm
    x_train = np.where(np.isfinite(train.rssi), train.rssi, -105.0)
    x_test = np.where(np.isfinite(test.rssi), test.rssi, -105.0)
    ten_lines = KNeighborsRegressor(n_neighbors=10, weights="distance").fit(x_train, train.xy).predict(x_test)
    assert baselines["reference-knn"]["mean"] == pytest.approx(np.linalg.norm(ten_lines - test.xy, axis=1).mean())
    centre = np.linalg.norm(train.xy.mean(0) - test.xy, axis=1)
    assert baselines["chance"]["p75"] == pytest.approx(np.percentile(centre, 75))
    m = result["metrics"]
    assert m["best_method_p75_vs_reference"] == pytest.approx(m["best_method_p75_error"] / m["reference_knn_p75_error"])
    assert m["best_method_mean_error"] < m["chance_mean_error"]


# -- review findings (the validated pick, the GP) ---------------------------------------------------
def test_a_stop_during_the_pick_carries_no_state_of_the_picks_training(monkeypatch):
    import beaconlib.survey.run as run_module

    def stopped(*args, **kwargs):
        raise Cancelled(state={"iteration": 7, "localizer": "the pick's own"})

    survey = synthetic_survey(1, points=120)
    spec = parse_spec(survey_spec(methods=["knn", "ranging"]))
    train, _ = split_survey(spec, survey)
    monkeypatch.setattr(run_module, "estimate_all", stopped)
    with pytest.raises(Cancelled) as caught:
        validated_pick(spec, train, None, _validation_of(spec, train))
    assert caught.value.state is None  # the run's checkpoint stays its own model's


def test_a_training_part_too_small_to_validate_on_takes_the_first_method_and_says_so():
    survey = synthetic_survey(2, points=4)
    spec = parse_spec(survey_spec(methods=["knn", "ranging"]))
    result = run_experiment(spec, survey=survey)
    dataset = result["survey"]["dataset"]
    assert dataset["best_method"] == "knn" and dataset["best_method_chosen_on"] == "first listed"
    assert "pick" not in result["survey"] and any("not validated" in w for w in result["survey"]["warnings"])
    validate_result(json.loads(json.dumps(result)))


def test_an_explicit_group_scheme_on_one_training_group_holds_positions_out_in_the_keep_study_too():
    survey = synthetic_survey(0, points=120)
    spec = parse_spec(survey_spec(methods=["knn"], validation={"by": "group"},
                                  keep={"k_min": 4, "k_max": 5, "selectors": ["random"], "draws": 2}))
    result = run_experiment(spec, survey=survey)
    assert result["survey"]["dataset"]["validation_by"] == "point" and result["survey"]["keep"]["curves"]["random"]


def test_the_gp_leaves_out_a_transmitter_the_training_part_never_heard():
    from beaconlib.survey.gp import MAX_CELLS, MAX_POSITIONS, _positions, gp_fingerprint, lattice

    survey = synthetic_survey(5, points=240)
    train, test = survey.split(["day1"], ["day2"])
    base = point_errors(gp_fingerprint(train, test.unplaced())[0], test.xy).mean()
    deaf = train.rssi.copy()
    deaf[:, 2] = np.nan  # heard in the test, never in training: no map to compare it with
    without = point_errors(gp_fingerprint(replace(train, rssi=deaf), test.unplaced())[0], test.xy).mean()
    assert without < 1.5 * base
    huge = replace(train, xy=train.xy * 200)  # a 4 km site: coarser cells, never more than the bound
    assert len(lattice(huge, 0.5)[0]) <= MAX_CELLS * 1.05
    many = synthetic_survey(1, points=MAX_POSITIONS + 300)
    assert len(_positions(many, -110.0)[0]) == MAX_POSITIONS  # capped before any pairwise distance
