"""kNN fingerprinting (seed 000 Sec. IV-B) with scikit-learn's neighbour search."""

from __future__ import annotations

import numpy as np
from sklearn import config_context
from sklearn.neighbors import KNeighborsRegressor

from beaconlib import interrupt

# scikit-learn's brute-force search works through the query x database distance matrix in
# blocks of this many MiB (its default is 1 GiB, which dominated a quick run's memory)
WORKING_MEMORY_MB = 128
# brute force beats a k-d tree on a few thousand fingerprints; the default database (~620k on map1,
# fingerprints in 8 dimensions) is searched far faster by the tree. Both are exact.
TREE_ABOVE = 20_000
# queries go in chunks (each query's answer is independent of the others), with a stop
# check between chunks
QUERY_CHUNK = 16_384


def search_algorithm(database_size: int) -> str:
    return "kd_tree" if database_size > TREE_ABOVE else "brute"


class KnnLocalizer:
    """Position = mean position of the k nearest fingerprints in power space."""

    def __init__(self, k: int = 5, algorithm: str | None = None):
        self.k = k
        self.algorithm = algorithm

    def fit(self, features: np.ndarray, positions: np.ndarray) -> KnnLocalizer:
        algorithm = self.algorithm or search_algorithm(len(features))
        self.model_ = KNeighborsRegressor(n_neighbors=min(self.k, len(features)), algorithm=algorithm)
        self.model_.fit(features, positions)
        return self

    def predict(self, features: np.ndarray) -> np.ndarray:
        parts = []
        with config_context(working_memory=WORKING_MEMORY_MB):
            for start in range(0, len(features), QUERY_CHUNK):
                interrupt.check()
                parts.append(self.model_.predict(features[start : start + QUERY_CHUNK]))
        return np.concatenate(parts) if parts else self.model_.predict(features)


def select_k(
    ks: list[int], train: tuple[np.ndarray, np.ndarray], validation: tuple[np.ndarray, np.ndarray]
) -> tuple[int, dict[int, float]]:
    """RMSE on the validation draw for every k (one neighbour query for the largest k);
    returns the best k and the table."""
    features, positions = train
    kmax = min(max(ks), len(features))
    search = KNeighborsRegressor(n_neighbors=kmax, algorithm=search_algorithm(len(features))).fit(features, positions)
    interrupt.check()
    parts = []
    with config_context(working_memory=WORKING_MEMORY_MB):
        for start in range(0, len(validation[0]), QUERY_CHUNK):
            interrupt.check()
            parts.append(search.kneighbors(validation[0][start : start + QUERY_CHUNK], n_neighbors=kmax)[1])
    idx = np.concatenate(parts) if parts else np.zeros((0, kmax), dtype=np.int64)
    neighbour_pos = positions[idx]  # (V, kmax, 2)
    table = {}
    for k in sorted(set(ks)):
        kk = min(k, kmax)
        pred = neighbour_pos[:, :kk].mean(1)
        table[k] = float(np.sqrt(((pred - validation[1]) ** 2).sum(-1).mean()))
    best = min(table, key=table.get)
    return best, table
