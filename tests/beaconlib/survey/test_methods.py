"""The localization methods on a synthetic survey: each beats guessing the training set's
centre by a wide margin, missing readings are handled, and k is chosen on held-out
positions."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.neighbors import KNeighborsRegressor

from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import fit_path_loss, wall_counts
from beaconlib.survey.methods import (
    fingerprints,
    floor_classifier,
    kernel_svm,
    knn,
    mlp,
    multilaterate_masked,
    ranges,
    ranging,
    validation_folds,
)
from beaconlib.survey.metrics import point_errors
from beaconlib.survey.run import receiver_height
from tests.beaconlib.survey.conftest import (
    HEIGHT,
    TRANSMITTERS,
    WIDTH,
    multi_floor_survey,
    synthetic_survey,
)


@pytest.fixture(scope="module")
def parts(survey_plan):
    train = synthetic_survey(10, points=600, plan=survey_plan, true={"sigma_db": 2.0})
    test = synthetic_survey(11, points=150, plan=survey_plan, true={"sigma_db": 2.0})
    return train, test


def _guess(train, test) -> float:
    return float(point_errors(np.tile(train.xy.mean(0), (len(test), 1)), test.xy).mean())


@pytest.mark.parametrize("method", ["knn", "weighted-knn", "kernel-svm", "mlp"])
def test_fingerprint_methods_beat_a_guess(parts, method):
    train, test = parts
    if method in ("knn", "weighted-knn"):
        estimates, extras = knn(train, test, weighted=method == "weighted-knn")
        assert extras["best_k"] in (1, 2, 3, 5, 8, 12, 20, 30)
    elif method == "kernel-svm":
        estimates, extras = kernel_svm(train, test, discs_per_side=6, samples=400)
        assert extras["training_samples"] == 400
    else:
        estimates, extras = mlp(train, test, hidden=(32, 32), iterations=300)
    error = point_errors(estimates, test.xy).mean()
    assert error < 0.5 * _guess(train, test), (method, error)


def test_ranging_with_the_fitted_model_beats_a_guess_and_counts_walls(parts, survey_plan):
    train, test = parts
    fit = fit_path_loss(train, survey_plan)
    bounds = (np.zeros(2), np.array([WIDTH, HEIGHT]))
    estimates, extras = ranging(fit, test, survey_plan, bounds)
    one_pass, _ = ranging(fit, test, None, bounds)
    assert extras["ranging_passes"] == 2
    error, first = point_errors(estimates, test.xy).mean(), point_errors(one_pass, test.xy).mean()
    assert error < 0.5 * _guess(train, test) and error < first


def test_exact_ranges_give_the_position_and_few_ranges_the_centroid():
    truth = np.array([[4.0, 3.0], [12.0, 9.0]])
    d = np.linalg.norm(truth[:, None] - TRANSMITTERS[None], axis=-1)
    d[1, 2:] = np.nan  # two ranges only: too few for a fix
    p = multilaterate_masked(TRANSMITTERS, d, np.zeros(2), np.array([WIDTH, HEIGHT]))
    assert np.allclose(p[0], truth[0], atol=1e-4)
    assert np.allclose(p[1], TRANSMITTERS[:2].mean(0))


def test_ranges_invert_the_model(survey_plan):
    fit = fit_path_loss(synthetic_survey(2), survey_plan)
    xy = np.array([[5.0, 5.0], [15.0, 11.0]])  # over 1 m from every transmitter
    walls = wall_counts(survey_plan, xy, TRANSMITTERS)
    truth = np.linalg.norm(xy[:, None] - TRANSMITTERS[None], axis=-1)
    assert walls.sum() > 0
    assert np.allclose(ranges(fit, fit.predict_dbm(xy), walls), truth)
    assert (ranges(fit, fit.predict_dbm(xy), None) >= truth - 1e-9).all()  # walls uncounted: farther


def test_not_heard_is_the_floor_value_and_validation_holds_out_whole_positions_or_blocks():
    survey = synthetic_survey(0, points=50, missing=0.3)
    X = fingerprints(survey, -110.0)
    assert np.isfinite(X).all() and (X[~np.isfinite(survey.rssi)] == -110.0).all()
    xy = np.repeat(np.arange(10.0)[:, None], 2, axis=1).repeat(5, axis=0)  # 10 positions x 5 windows
    fold, how = validation_folds(xy, seed=0, by="point", folds=5)
    assert how == {"by": "point", "folds": 5, "block_m": None, "groups": 10}
    for f in range(5):
        assert (fold == f).sum() == 10 and not set(map(tuple, xy[fold == f])) & set(map(tuple, xy[fold != f]))
    fold, how = validation_folds(xy, seed=0, folds=3, block=2.5)  # blocks of 2.5 m: positions 0-2, 3-4, 5-7, 8-9
    assert how["groups"] == 4 and how["folds"] == 3
    block = np.floor(xy[:, 0] / 2.5)
    for b in np.unique(block):
        assert len(set(fold[block == b].tolist())) == 1  # a block is never split between folds


@pytest.mark.parametrize("weighted", [False, True])
def test_the_validation_curve_agrees_with_scikit_learn(parts, weighted):
    train, _ = parts
    fold, _ = validation_folds(train.xy, seed=0)
    X = fingerprints(train)
    _, extras = knn(train, train, weighted=weighted, ks=(1, 4, 9), seed=0)
    total = {k: 0.0 for k in (1, 4, 9)}
    for f in np.unique(fold):
        held = fold == f
        for k in total:
            model = KNeighborsRegressor(n_neighbors=k, weights="distance" if weighted else "uniform")
            model.fit(X[~held], train.xy[~held])
            total[k] += np.linalg.norm(model.predict(X[held]) - train.xy[held], axis=1).sum()
    for k in total:
        assert extras[f"validation_mean_error_k{k}"] == pytest.approx(total[k] / len(train))
    curve = extras["validation"]
    assert curve["values"] == [1, 4, 9] and curve["chosen"] == extras["best_k"] == min(total, key=total.get)


def twin_day(seed: int, positions: int, twin: float, windows: int = 3, shadow: float = 6.0) -> Survey:
    """A day of a survey: ``positions`` points, each (with ``twin``) beside a second one
    ``twin`` metres off that shares its shadowing (6 dB per transmitter, new every day)."""
    rng = np.random.default_rng(seed)
    base = rng.uniform([0.5, 0.5], [WIDTH - 0.5, HEIGHT - 0.5], (positions, 2))
    shade = rng.normal(0, shadow, (positions, len(TRANSMITTERS)))
    if twin:
        base, shade = np.vstack([base, base + [twin, 0.0]]), np.vstack([shade, shade])
    xy, shade = np.repeat(base, windows, 0), np.repeat(shade, windows, 0)
    d = np.maximum(np.linalg.norm(xy[:, None] - TRANSMITTERS[None], axis=-1), 1.0)
    rssi = np.clip(-45 - 22 * np.log10(d) + shade + rng.normal(0, 2.0, shade.shape), -129, -1)
    return Survey([f"tx{i}" for i in range(len(TRANSMITTERS))], TRANSMITTERS, None, None, xy, None, None,
                  np.array(["day"] * len(xy), dtype=object), rssi)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_k_is_chosen_with_whole_blocks_out_not_on_near_duplicates(seed):
    """Issue 26, finding 3: surveyed points 0.3 m from a neighbour that shares their
    shadowing. Held out one position at a time, the neighbour answers and k = 1-2 wins; the
    next day's points have their own shadowing and want a large k. Whole blocks out, the
    validation sees what the test sees."""
    train, test = twin_day(seed, 150, 0.3), twin_day(100 + seed, 150, 0.0)
    chosen, extras = knn(train, test, seed=seed)
    by_point, point_extras = knn(train, test, seed=seed, validation={"by": "point"})
    assert extras["validation"]["by"] == "block" and extras["best_k"] >= 12 and point_extras["best_k"] <= 3
    assert point_errors(chosen, test.xy).mean() < 0.85 * point_errors(by_point, test.xy).mean()


def test_the_floor_classifier_finds_the_floor_and_ranging_takes_the_floors_off():
    train, test = multi_floor_survey(10, points=200), multi_floor_survey(11, points=60)
    floor, curve = floor_classifier(train, test.unplaced())
    assert (
        (floor == test.floor).mean() > 0.9
        and curve["score"] == "floor_miss_rate"
        and curve["chosen"] in curve["values"]
    )
    fit = fit_path_loss(train)
    bounds = (np.zeros(2), np.array([WIDTH, HEIGHT]))
    height = receiver_height(train, floor)
    with_floors = point_errors(ranging(fit, test.unplaced(), None, bounds, height, floor)[0], test.xy).mean()
    without = point_errors(ranging(fit, test.unplaced(), None, bounds, height)[0], test.xy).mean()
    assert with_floors < 0.9 * without  # 4.3 against 5.2 m here
