"""The localization methods on a synthetic survey: each beats guessing the training set's
centre by a wide margin, missing readings are handled, and k is chosen on held-out
positions."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.neighbors import KNeighborsRegressor

from beaconlib.survey.fit import fit_path_loss, wall_counts
from beaconlib.survey.methods import (
    fingerprints,
    kernel_svm,
    knn,
    mlp,
    multilaterate_masked,
    ranges,
    ranging,
    validation_positions,
)
from beaconlib.survey.metrics import point_errors
from tests.beaconlib.survey.conftest import HEIGHT, TRANSMITTERS, WIDTH, synthetic_survey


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


def test_not_heard_is_the_floor_value_and_validation_holds_out_whole_positions():
    survey = synthetic_survey(0, points=50, missing=0.3)
    X = fingerprints(survey, -110.0)
    assert np.isfinite(X).all() and (X[~np.isfinite(survey.rssi)] == -110.0).all()
    xy = np.repeat(np.arange(10.0)[:, None], 2, axis=1).repeat(5, axis=0)  # 10 positions x 5 windows
    held = validation_positions(xy, seed=0)
    assert held.sum() == 10 and len(np.unique(xy[held], axis=0)) == 2
    assert not set(map(tuple, xy[held])) & set(map(tuple, xy[~held]))


@pytest.mark.parametrize("weighted", [False, True])
def test_the_validation_table_agrees_with_scikit_learn(parts, weighted):
    train, _ = parts
    held = validation_positions(train.xy, seed=0)
    X = fingerprints(train)
    _, extras = knn(train, train.subset(held), weighted=weighted, ks=(1, 4, 9), seed=0)
    for k in (1, 4, 9):
        model = KNeighborsRegressor(n_neighbors=k, weights="distance" if weighted else "uniform")
        model.fit(X[~held], train.xy[~held])
        expected = np.linalg.norm(model.predict(X[held]) - train.xy[held], axis=1).mean()
        assert extras[f"validation_mean_error_k{k}"] == pytest.approx(expected)
