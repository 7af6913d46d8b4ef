"""Builds split into chunks (so that ``interrupt.check()`` runs between them) give the
one-piece results bit for bit."""

import numpy as np
import pytest
import torch

from beaconlib.baselines import knn
from beaconlib.baselines.knn import KnnLocalizer, select_k
from beaconlib.network import kernels
from beaconlib.sim import geometry, maps, propagation
from beaconlib.sim.geometry import count_crossings, lattice_crossings
from beaconlib.sim.maps import load_map
from beaconlib.sim.propagation import RFModel


@pytest.fixture(scope="module")
def plan():
    return load_map("map3")  # 237 walls


def test_crossing_counts_in_site_and_wall_blocks(plan, monkeypatch):
    points = torch.rand((12, 2), dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 0.7
    whole = count_crossings(points, plan.sites, plan.walls)
    for elements in (20_000, 1_000, 100):  # blocks of sites x walls, then of walls alone
        monkeypatch.setattr(geometry, "_CHUNK_ELEMENTS", elements)
        assert torch.equal(count_crossings(points, plan.sites, plan.walls), whole), elements


def test_lattice_in_wall_chunks(plan, monkeypatch):
    whole = lattice_crossings(plan, 0.01, 0.01, 0.02, 50, 35)
    assert whole.abs().sum() > 0
    for elements in (20_000, 1):
        monkeypatch.setattr(geometry, "_LATTICE_CHUNK_ELEMENTS", elements)
        assert torch.equal(lattice_crossings(plan, 0.01, 0.01, 0.02, 50, 35), whole), elements


def test_amplitude_table_in_row_chunks(plan, monkeypatch):
    rf = RFModel()
    points = torch.rand((3000, 2), generator=torch.Generator().manual_seed(2))
    sites = torch.tensor(np.array(plan.sites), dtype=torch.float32)
    counts = count_crossings(points.double(), plan.sites, plan.walls)
    whole = rf.amplitudes_from(points, sites, counts)
    for elements in (4_000_000, 100_000, 625):  # 6400, 160 and the minimum of 64 rows a chunk
        monkeypatch.setattr(propagation, "_TABLE_CHUNK_ELEMENTS", elements)
        assert torch.equal(rf.amplitude_table(points, sites, counts), whole), elements
    few = sites[:8]  # few sites: cdist's direct path for <= 25 x 25, which short chunks would take
    whole = rf.amplitudes_from(points[:3010], few, counts[:3010, :8])
    monkeypatch.setattr(propagation, "_TABLE_CHUNK_ELEMENTS", 8 * 100)  # 100 rows, 10 left over
    assert torch.equal(rf.amplitude_table(points[:3010], few, counts[:3010, :8]), whole)


def test_knn_queries_in_chunks(monkeypatch):
    rng = np.random.default_rng(0)
    features, positions = rng.random((30_000, 8)), rng.random((30_000, 2))
    queries = (rng.random((5_000, 8)), rng.random((5_000, 2)))
    model = KnnLocalizer(5).fit(features, positions)
    whole, (best, table) = model.predict(queries[0]), select_k([1, 5, 10], (features, positions), queries)
    monkeypatch.setattr(knn, "QUERY_CHUNK", 333)
    assert np.array_equal(model.predict(queries[0]), whole)
    assert select_k([1, 5, 10], (features, positions), queries) == (best, table)


@pytest.mark.parametrize("kind", ["first-tier", "second-tier", "third-tier"])
@pytest.mark.parametrize("model", ["gaussian", "polynomial"])
def test_network_matrices_in_row_chunks(monkeypatch, kind, model):
    pos = np.random.default_rng(3).uniform(0, 10, (300, 2))
    whole_s = kernels.signal_matrix(pos, model, 2.0, 0.2, np.random.default_rng(4))
    whole_k = kernels.tier_kernels(whole_s, kind, delta=0.5)
    monkeypatch.setattr(kernels, "_ROW_ELEMENTS", 1000)
    s = kernels.signal_matrix(pos, model, 2.0, 0.2, np.random.default_rng(4))
    assert np.array_equal(s, whole_s)
    assert np.array_equal(kernels.tier_kernels(s, kind, delta=0.5), whole_k)


def test_snap_in_chunks(plan, monkeypatch):
    points = np.random.default_rng(5).uniform(0, 0.7, (2000, 2))
    whole = plan.snap(points)
    monkeypatch.setattr(maps, "_SNAP_CHUNK_ELEMENTS", 1000)
    assert np.array_equal(plan.snap(points), whole)
    d2 = ((points[:, None] - plan.sites[None]) ** 2).sum(-1)
    assert np.array_equal(whole, d2.argmin(1))
