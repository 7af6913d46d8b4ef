import numpy as np
import pytest
from scipy.optimize import least_squares

from beaconlib.baselines.knn import KnnLocalizer, select_k
from beaconlib.baselines.ranging import RangingLocalizer, multilaterate
from beaconlib.errors import BeaconLabError
from beaconlib.experiments import run_experiment
from beaconlib.network.discs import DiscLocalizer
from beaconlib.sim.layouts import Placement, make_placement
from beaconlib.sim.maps import load_map
from beaconlib.specs import parse_spec


def test_knn_with_k1_on_noise_free_data_returns_the_training_point():
    rng = np.random.default_rng(0)
    features, positions = rng.random((50, 8)), rng.random((50, 2))
    pred = KnnLocalizer(k=1).fit(features, positions).predict(features[[3, 17]])
    assert np.allclose(pred, positions[[3, 17]])


def test_select_k_picks_the_lowest_validation_rmse():
    rng = np.random.default_rng(1)
    pos = rng.random((400, 2))
    feats = np.hstack([pos, pos]) + rng.normal(0, 0.05, (400, 4))
    val_pos = rng.random((100, 2))
    val = (np.hstack([val_pos, val_pos]) + rng.normal(0, 0.05, (100, 4)), val_pos)
    best, table = select_k([1, 5, 10, 20], (feats, pos), val)
    assert best == min(table, key=table.get) and table[1] > table[best]


def test_large_databases_use_a_tree_with_the_same_answers():
    rng = np.random.default_rng(0)
    features, positions = rng.random((30_000, 8)) ** 3, rng.random((30_000, 2))
    queries = rng.random((500, 8)) ** 3
    tree = KnnLocalizer(k=10).fit(features, positions)
    assert tree.model_._fit_method == "kd_tree"  # above 20k fingerprints
    brute = KnnLocalizer(k=10, algorithm="brute").fit(features, positions)
    np.testing.assert_allclose(tree.predict(queries), brute.predict(queries), atol=1e-12)


def test_grid_fingerprints_draw_each_point_independently():
    import torch

    from beaconlib.baselines.fingerprints import grid_fingerprints
    from beaconlib.sim.propagation import RFModel

    plan = load_map("map1")
    placement = make_placement(plan, layout="nbp:beacon6", channels=8)
    features, positions = grid_fingerprints(plan, RFModel(), placement, 0.05, 3, torch.Generator().manual_seed(0))
    points = len(positions) // 3
    assert features.shape == (3 * points, 8) and len(positions) == 3 * points
    np.testing.assert_array_equal(positions[:points], positions[2 * points:])  # the same grid, three draws
    assert not np.allclose(features[:points], features[points:2 * points])  # fresh phases and noise


def test_multilateration_recovers_a_position_from_exact_distances():
    beacons = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.7], [1.0, 0.7]])
    truth = np.array([[0.3, 0.2], [0.8, 0.6], [0.5, 0.35]])
    d = np.linalg.norm(truth[:, None] - beacons[None], axis=-1)
    assert np.allclose(multilaterate(beacons, d), truth, atol=1e-6)


def test_multilateration_agrees_with_scipy_on_noisy_distances():
    rng = np.random.default_rng(2)
    beacons = rng.random((6, 2))
    truth = rng.random((5, 2))
    d = np.linalg.norm(truth[:, None] - beacons[None], axis=-1) * rng.uniform(0.9, 1.1, (5, 6))
    ours = multilaterate(beacons, d, iterations=60)
    for i in range(5):
        ref = least_squares(lambda p, di=d[i]: np.linalg.norm(p - beacons, axis=1) - di, ours[i] + 0.01).x
        assert np.allclose(ours[i], ref, atol=1e-4)


def test_ranging_fits_the_path_loss_and_localizes():
    beacons = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.6], [0.9, 0.6]])
    placement = Placement(beacons, np.arange(4), 4)
    rng = np.random.default_rng(3)
    pos = rng.random((300, 2)) * [1.0, 0.7]
    powers = 6.25e-4 * np.linalg.norm(pos[:, None] - beacons[None], axis=-1) ** -2.0
    model = RangingLocalizer(placement).fit(powers, pos)
    assert np.allclose(model.coef_[:, 1], -2.0, atol=1e-6)
    assert np.allclose(model.predict(powers[:10]), pos[:10], atol=1e-4)


def test_ranging_rejects_shared_channels():
    plan = load_map("map1")
    with pytest.raises(BeaconLabError, match="one beacon per channel"):
        RangingLocalizer(make_placement(plan, layout="nbp:beacon9", channels=8))


def test_disc_localizer_claims_points_near_their_disc_centres():
    rng = np.random.default_rng(4)
    pos = rng.random((600, 2))
    feats = np.hstack([pos, np.sin(3 * pos)])
    model = DiscLocalizer(discs_per_side=6, C=100.0, gamma=5.0).fit(feats, pos)
    test = rng.random((100, 2))
    err = np.linalg.norm(model.predict(np.hstack([test, np.sin(3 * test)])) - test, axis=1)
    assert err.mean() < 0.12  # uninformed guessing gives about 0.38


@pytest.mark.parametrize("inference", [{"kind": "knn", "knn": {"fingerprint_step": 0.04}},
                                       {"kind": "kernel-svm", "svm": {"samples": 300, "discs_per_side": 4}},
                                       {"kind": "ranging", "ranging": {"samples": 300}}])
def test_every_baseline_runs_from_a_spec(inference):
    layout = {"kind": "fixed", "layout": "perimeter", "count": 8}
    spec = parse_spec({"preset": "smoke", "placement": layout, "inference": inference})
    result = run_experiment(spec)
    m = result["metrics"]
    assert 0 < m["rmse"] < 0.5 and m["num_beacons"] == 8
    assert {"mean_error", "median_error", "p75_error", "p90_error", "max_error"} <= set(m)
    if inference["kind"] == "knn":
        assert m["best_k"] in (1, 5, 10, 20) and result["history"]["k"] == [1, 5, 10, 20]


@pytest.mark.parametrize("knn,too_many", [({"fingerprint_step": 0.0006, "fingerprint_draws": 100}, "fingerprint_draws"),
                                           ({"fingerprint_step": 0.001, "validation_draws": 100}, "validation_draws")])
def test_a_fingerprint_database_too_large_is_refused_by_name(knn, too_many):
    spec = parse_spec({"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                       "inference": {"kind": "knn", "knn": knn}})
    with pytest.raises(BeaconLabError, match="inference.knn") as info:
        run_experiment(spec)
    assert "fingerprints" in str(info.value) and too_many in str(info.value)
