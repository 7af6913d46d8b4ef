"""kNN evaluation throughput: our KnnLocalizer (scikit-learn, algorithm chosen by it) vs
scikit-learn's brute force on the same arrays (beacon9 fingerprints, 8 channels)."""

from __future__ import annotations

import time

import numpy as np
import torch
from sklearn.neighbors import KNeighborsRegressor

import _common  # noqa: F401
from _common import report
from beaconlib.baselines.fingerprints import grid_fingerprints, random_fingerprints
from beaconlib.baselines.knn import KnnLocalizer
from beaconlib.sim.layouts import make_placement
from beaconlib.sim.maps import load_map
from beaconlib.sim.propagation import RFModel


def main():
    plan = load_map("map1")
    placement = make_placement(plan, layout="nbp:beacon9", channels=8)
    gen = torch.Generator().manual_seed(0)
    train = grid_fingerprints(plan, RFModel(), placement, 0.01, 1, gen)
    queries, _ = random_fingerprints(plan, RFModel(), placement, 50_000, gen)
    ours = KnnLocalizer(k=10).fit(*train)
    started = time.perf_counter()
    a = ours.predict(queries)
    t_ours = time.perf_counter() - started
    brute = KNeighborsRegressor(n_neighbors=10, algorithm="brute").fit(*train)
    started = time.perf_counter()
    b = brute.predict(queries)
    t_brute = time.perf_counter() - started
    assert np.allclose(a, b, atol=1e-6)
    report("knn_eval", database=len(train[0]), queries=len(queries), ours_queries_per_s=len(queries) / t_ours,
           brute_queries_per_s=len(queries) / t_brute, speedup_vs_brute=t_brute / t_ours)


if __name__ == "__main__":
    main()
