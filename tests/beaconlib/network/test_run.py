from __future__ import annotations

import numpy as np
import pytest
from sklearn.svm import SVC

from beaconlib.experiments import run_experiment
from beaconlib.network.kernels import signal_matrix, tier_kernels
from beaconlib.network.sensors import in_region, unit_grid
from beaconlib.results import result_document, validate_result
from beaconlib.specs import parse_spec


def test_coarse_classifier_separates_an_easy_region():
    rng = np.random.default_rng(1)
    base, test = unit_grid(15, 10.0), unit_grid(40, 10.0)
    S = signal_matrix(np.vstack([base, test]), "gaussian", 1.0, 0.0, rng)
    K = tier_kernels(S, "first-tier")
    centre = np.array([5.0, 5.0])
    labels = in_region(base, centre, 4.0)
    svm = SVC(C=100.0, kernel="precomputed").fit(K[:225, :225], labels.astype(int))
    truth = in_region(test, centre, 4.0)
    wrong = (svm.predict(K[225:, :225]).astype(bool) != truth).sum()
    assert wrong / truth.sum() < 0.25 and truth.sum() > 50


def test_fine_grained_simulation_from_a_spec():
    spec = parse_spec({"kind": "network-localization", "network": {"base_sensors": 64, "unknown_per_side": 10}})
    result = run_experiment(spec)
    m = result["metrics"]
    assert m["num_unknown"] == 100 and m["mean_error"] < 1.5  # field is 10 x 10
    assert len(result["estimates"]["estimated"]) == 100


def test_real_signal_matrix_from_csv(tmp_path):
    rng = np.random.default_rng(2)
    base, unknown = unit_grid(5, 40.0), rng.uniform(5, 35, (9, 2))
    S = signal_matrix(np.vstack([base, unknown]), "gaussian", 200.0, 0.01, rng)
    np.savetxt(tmp_path / "s.csv", S, delimiter=",")
    np.savetxt(tmp_path / "b.csv", base, delimiter=",")
    spec = parse_spec({"kind": "network-localization", "network": {
        "signal_csv": str(tmp_path / "s.csv"), "base_positions_csv": str(tmp_path / "b.csv"),
        "discs_per_side": 5, "radius": 12.0}})
    result = run_experiment(spec)
    est = np.array(result["estimates"]["estimated"])
    assert est.shape == (9, 2) and np.linalg.norm(est - unknown, axis=1).mean() < 12


def test_coarse_study_on_a_real_signal_matrix(tmp_path):
    """Regression: ``study: coarse`` with ``signal_csv`` crashed on the missing truth. A
    measured matrix has no positions for the unknown sensors: the result says which ones
    the classifier puts in the region (centred on the base sensors' bounding box) and the
    base sensors' training error, and no error against a truth."""
    rng = np.random.default_rng(3)
    base, unknown = unit_grid(15, 10.0), rng.uniform(0.5, 9.5, (300, 2))
    S = signal_matrix(np.vstack([base, unknown]), "gaussian", 1.0, 0.0, rng)
    np.savetxt(tmp_path / "s.csv", S, delimiter=",")
    np.savetxt(tmp_path / "b.csv", base, delimiter=",")
    spec = parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "signal_csv": str(tmp_path / "s.csv"), "base_positions_csv": str(tmp_path / "b.csv"),
        "kernel": "first-tier", "region_radius": 4.0, "C": 100.0}})
    result = run_experiment(spec)
    m, est = result["metrics"], result["estimates"]
    assert m["num_base_sensors"] == 225 and m["num_unknown"] == 300
    assert (m["region_centre_x"], m["region_centre_y"]) == pytest.approx((5.0, 5.0))
    assert not {"misclassified", "test_error", "failure_rate"} & set(m) and "true" not in est
    predicted = np.array(est["inside_predicted"])
    assert predicted.shape == (300,) and m["predicted_inside"] == predicted.sum()
    assert 0 <= m["training_error"] < 0.1
    truth = in_region(unknown, np.array([5.0, 5.0]), 4.0)  # known to the test only
    assert truth.sum() > 10 and (predicted & truth).sum() >= 0.7 * truth.sum()  # most of the region found
    assert (predicted == truth).mean() > 0.95
    validate_result(result_document(result))


def test_coarse_simulation_reports_errors_against_the_truth():
    spec = parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 225, "unknown_per_side": 20, "sigma": 1.0, "tau": 0.0,
        "kernel": "first-tier", "region_radius": 4.0, "C": 100.0}})
    result = run_experiment(spec)
    m = result["metrics"]
    assert m["failure_rate"] < 0.1 and m["misclassified"] == round(m["failure_rate"] * 400)
    assert len(result["estimates"]["true"]) == len(result["estimates"]["inside_predicted"]) == 400
