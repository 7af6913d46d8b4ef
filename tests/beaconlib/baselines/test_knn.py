from __future__ import annotations

import numpy as np
import pytest

from beaconlib.baselines import knn
from beaconlib.baselines.knn import KnnLocalizer, select_k


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_knn_queries_in_chunks(monkeypatch):
    rng = np.random.default_rng(0)
    features, positions = rng.random((30_000, 8)), rng.random((30_000, 2))
    queries = (rng.random((5_000, 8)), rng.random((5_000, 2)))
    model = KnnLocalizer(5).fit(features, positions)
    whole, (best, table) = model.predict(queries[0]), select_k([1, 5, 10], (features, positions), queries)
    monkeypatch.setattr(knn, "QUERY_CHUNK", 333)
    assert np.array_equal(model.predict(queries[0]), whole)
    assert select_k([1, 5, 10], (features, positions), queries) == (best, table)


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
