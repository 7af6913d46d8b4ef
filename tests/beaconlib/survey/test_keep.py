"""Which transmitters to keep, on a synthetic survey with a planted best subset: four
transmitters on a ring inside a 20 m x 15 m floor read with 2 dB of noise, and four
clustered in its far corner read with 14 dB and mostly not heard. The best four are the
ring's; CRLB-greedy finds them, the learned selection (300 iterations) beats random clearly
and random's mean is worse; the curves have their shape and the result document takes
them; bad options name the field."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from beaconlib import load_map
from beaconlib.errors import BeaconLabError
from beaconlib.experiments import run_experiment
from beaconlib.results import validate_result
from beaconlib.specs import format_validation_error, parse_spec
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import distances, fit_path_loss
from beaconlib.survey.keep import crlb_greedy, keep_study, restrict, score
from beaconlib.survey.run import split_survey
from beaconlib.survey_spec import keep_range

WIDTH, HEIGHT = 20.0, 15.0
GOOD = np.array([[4.0, 3.0], [16.0, 3.0], [16.0, 12.0], [4.0, 12.0]])
BAD = np.array([[18.5, 13.5], [19.5, 13.5], [19.5, 14.5], [18.5, 14.5]])
IDS = ["c0", "c1", "c2", "c3", "m0", "m1", "m2", "m3"]
CORNERS = {"c0", "c1", "c2", "c3"}  # the ring


def planted(seed: int = 0, positions: int = 60, windows: int = 4) -> Survey:
    """``positions`` surveyed points per day (two days), ``windows`` samples each."""
    rng = np.random.default_rng(seed)
    tx = np.vstack([GOOD, BAD])
    xy = np.repeat(rng.uniform([0.5, 0.5], [WIDTH - 0.5, HEIGHT - 0.5], (2 * positions, 2)), windows, 0)
    bare = Survey(IDS, tx, None, None, xy, None, None, np.array(["g"] * len(xy), dtype=object),
                  np.full((len(xy), len(IDS)), -50.0))
    sigma = np.array([2.0] * 4 + [14.0] * 4)
    rssi = -45.0 - 22.0 * np.log10(np.maximum(distances(bare, xy), 1.0)) + rng.normal(0, 1, (len(xy), 8)) * sigma
    heard = rng.random(rssi.shape) < np.array([1.0] * 4 + [0.35] * 4)
    rssi = np.where(heard, np.clip(rssi, -129.0, -1.0), np.nan)
    group = np.array(["day1"] * (positions * windows) + ["day2"] * (positions * windows), dtype=object)
    return Survey(IDS, tx, None, None, xy, None, None, group, rssi)


def keep_spec(**keep) -> dict:
    return {"kind": "survey", "seed": 2, "preset": "smoke",
            "survey": {"dataset": "unused", "split": {"by": "group", "train": ["day1"], "test": ["day2"]},
                       "methods": ["weighted-knn"], "keep": keep}}


@pytest.fixture(scope="module")
def parts():
    survey = planted()
    spec = parse_spec(keep_spec())
    train, test = split_survey(spec, survey)
    return spec, train, test, fit_path_loss(train, None)


def test_crlb_greedy_under_the_fitted_model_finds_the_ring(parts):
    _, train, _, fit = parts
    order, bounds = crlb_greedy(fit, train, 8)
    assert {IDS[i] for i in order[:4]} == CORNERS and sorted(order) == list(range(8))
    assert bounds[0] is None and all(b is not None for b in bounds[2:])
    assert all(b2 <= b1 + 1e-12 for b1, b2 in zip(bounds[2:], bounds[3:], strict=False))  # more never hurts


def test_the_ring_scores_best_and_a_subset_sees_only_its_columns(parts):
    _, train, test, fit = parts
    corners = score([0, 1, 2, 3], train, test, fit).mean()
    middle = score([4, 5, 6, 7], train, test, fit).mean()
    assert corners < 0.6 * middle
    part = restrict(test, [5, 1])
    assert part.transmitters == ["m1", "c1"] and np.array_equal(part.rssi, test.rssi[:, [5, 1]], equal_nan=True)


@pytest.mark.slow
def test_the_study_finds_the_planted_subset_and_random_is_worse(parts):
    spec, train, test, fit = parts
    study = keep_study(parse_spec(keep_spec(learned_iterations=300, draws=15)), fit, train, test, None)
    curves = study["curves"]
    assert study["transmitters"] == 8 and set(curves) == {"crlb-greedy", "learned", "random"}
    for curve in curves.values():
        assert curve["k"] == [3, 4, 5, 6, 7, 8] and len(curve["mean_error"]) == len(curve["p75_error"]) == 6
    greedy, learned, random = curves["crlb-greedy"], curves["learned"], curves["random"]
    assert set(greedy["subsets"][1]) == CORNERS and set(greedy["subsets"][0]) < CORNERS
    assert all(len(s) == k for s, k in zip(learned["subsets"], learned["k"], strict=True))
    assert random["subsets"] is None and len(random["spread"]) == 6 and random["spread"][-1] == 0.0
    for i in (0, 1):  # k = 3, 4: random's mean is clearly worse than both selectors'
        assert greedy["mean_error"][i] < 0.8 * random["mean_error"][i]
        assert learned["mean_error"][i] < 0.85 * random["mean_error"][i]  # 0.53-0.75 over seeds 0, 1, 2, 5
    assert greedy["mean_error"][-1] == pytest.approx(random["mean_error"][-1])  # k = K: all of them


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_moving_the_test_positions_changes_no_chosen_subset(parts):
    """The selectors choose from the training part: the test positions score them only."""
    spec, train, test, fit = parts
    study = parse_spec(keep_spec(k_min=3, k_max=5, learned_iterations=3, draws=2))
    far = replace(test, xy=test.xy[::-1] + np.array([300.0, -40.0]))
    torch.set_num_threads(1)
    first, second = keep_study(study, fit, train, test, None), keep_study(study, fit, train, far, None)
    for selector in ("crlb-greedy", "learned"):
        assert first["curves"][selector]["subsets"] == second["curves"][selector]["subsets"]
    assert first["curves"]["crlb-greedy"]["crlb"] == second["curves"]["crlb-greedy"]["crlb"]
    assert second["curves"]["random"]["mean_error"][0] > 100  # scored where the points were moved


def test_a_survey_run_with_keep_gives_a_valid_result_and_forgeries_are_refused():
    spec = parse_spec(keep_spec(k_min=3, k_max=4, selectors=["crlb-greedy", "random"], draws=3))
    result = run_experiment(spec, survey=planted(1, positions=30, windows=2))
    doc = validate_result(result)
    keep = doc.survey.keep
    assert keep.method == "weighted-knn" and keep.curves["crlb-greedy"].k == [3, 4]
    assert set(keep.curves["crlb-greedy"].subsets[1]) == CORNERS
    assert "keep_seconds" in result["timing"]
    for forge, where in [
        (lambda c: c["crlb-greedy"].update(mean_error=[1.0]), "mean_error has 1 entries"),
        (lambda c: c["crlb-greedy"].update(k=[4, 3]), "strictly increasing"),
        (lambda c: c["crlb-greedy"]["subsets"].__setitem__(0, ["c0", "c0", "c1"]), "distinct"),
        (lambda c: c["crlb-greedy"]["subsets"].__setitem__(0, ["c0", "c1", "zz"]), "unknown transmitter"),
        (lambda c: c["random"].update(p75_error=[-1.0, 1.0]), "greater than or equal"),
        (lambda c: c["random"].update(bogus=1), "Extra inputs"),
        (lambda c: c["random"].update(k=[3, 9]), "of 8 transmitters"),
    ]:
        forged = validate_result(result).model_dump(mode="json")
        forge(forged["survey"]["keep"]["curves"])
        with pytest.raises(ValidationError, match=where) as info:
            validate_result(forged)
        error = info.value.errors()[0]
        assert error["loc"][:2] == ("survey", "keep") or (error["loc"] == ("survey",) and "keep." in error["msg"])


def test_without_keep_there_is_no_study():
    spec = parse_spec({**keep_spec(), "survey": {**keep_spec()["survey"], "keep": None}})
    result = run_experiment(spec, survey=planted(1, positions=20, windows=2))
    assert "keep" not in result["survey"] and validate_result(result).survey.keep is None


@pytest.mark.parametrize("keep, field", [
    ({"k_min": 0}, "survey.keep.k_min"), ({"k_min": 4, "k_max": 3}, "survey.keep"),
    ({"selectors": ["random", "random"]}, "survey.keep"), ({"selectors": ["best"]}, "survey.keep.selectors.0"),
    ({"draws": 0}, "survey.keep.draws"), ({"method": "sim-to-real"}, "survey.keep.method"),
    ({"learned_iterations": 0}, "survey.keep.learned_iterations"), ({"k_mni": 3}, "survey.keep.k_mni"),
])
def test_bad_keep_options_name_the_field(keep, field):
    with pytest.raises(ValidationError) as info:
        parse_spec(keep_spec(**keep))
    assert format_validation_error(info.value).startswith(f"{field}:")


@pytest.mark.parametrize("k_min, k_max, field", [(9, None, "survey.keep.k_min"), (3, 9, "survey.keep.k_max"),
                                                  (0, None, "survey.keep.k_min"), (5, 4, "survey.keep.k_max")])
def test_a_range_beyond_the_installed_transmitters_is_refused(k_min, k_max, field):
    with pytest.raises(BeaconLabError) as info:
        keep_range(k_min, k_max, 8)
    assert info.value.field == field
    with pytest.raises(BeaconLabError, match="exceeds the survey's 8 transmitters"):
        run_experiment(parse_spec(keep_spec(k_min=9)), survey=planted(1, positions=20, windows=2))


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_the_keep_example_runs_on_the_example_data():
    """examples/survey_tetam_keep.json, cut to k = 3..4 and 3 draws (the full study is the
    README's figure, benchmarks/survey_keep.py)."""
    root = Path(__file__).resolve().parents[3]
    spec = json.loads((root / "examples" / "survey_tetam_keep.json").read_text())
    examples = root / "examples"  # the example names its files relative to its folder
    spec["map"], spec["survey"]["dataset"] = str(examples / spec["map"]), str(examples / spec["survey"]["dataset"])
    spec["survey"]["keep"].update(k_max=4, draws=3, learned_iterations=5)
    parsed = parse_spec(spec)
    result = run_experiment(parsed, plan=load_map(parsed.map))
    keep = validate_result(result).survey.keep
    assert keep.transmitters == 12 and set(keep.curves) == {"crlb-greedy", "learned", "random"}
    assert all(c.k == [3, 4] for c in keep.curves.values())
    assert [len(s) for s in keep.curves["crlb-greedy"].subsets] == [3, 4]
