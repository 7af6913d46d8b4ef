import numpy as np
import pytest
from sklearn.svm import SVC

from beaconlib.experiments import run_experiment
from beaconlib.network import in_region, signal_matrix, tier_kernels, unit_grid
from beaconlib.specs import parse_spec


@pytest.mark.parametrize("kind", ["first-tier", "second-tier", "third-tier"])
def test_kernel_tiers_are_psd(kind):
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 10, (40, 2))
    S = signal_matrix(pos, "gaussian", 2.0, 0.2, rng)
    K = tier_kernels(S, kind, delta=0.5)
    assert np.allclose(K, K.T)
    assert np.linalg.eigvalsh(K).min() > -1e-8 * np.abs(K).max()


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
