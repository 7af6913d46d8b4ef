"""Builds split into chunks (so that ``interrupt.check()`` runs between them) give the
one-piece results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from beaconlib.sim import geometry
from beaconlib.sim.geometry import count_crossings, crossing_lattice, lattice_crossings
from beaconlib.sim.maps import from_dict, load_map


def box_plan(walls, sites):
    return from_dict({"name": "t", "width": 1, "height": 1, "walls": walls, "sites": sites})


coord = st.floats(0.0, 1.0, allow_nan=False).map(lambda v: round(v, 3))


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


def test_hand_drawn_crossings():
    walls = [[0.5, 0.0, 0.5, 1.0], [0.0, 0.5, 1.0, 0.5], [0.7, 0.1, 0.9, 0.1]]
    sites = torch.tensor([[0.9, 0.9], [0.1, 0.1]], dtype=torch.float64)
    points = torch.tensor(
        [[0.1, 0.1], [0.9, 0.1], [0.9, 0.8], [0.8, 0.05]], dtype=torch.float64
    )
    counts = count_crossings(points, sites, torch.tensor(walls, dtype=torch.float64))
    # (0.1,0.1)->(0.9,0.9) crosses both long walls; ->itself none
    assert counts[0].tolist() == [2, 0]
    # (0.9,0.1)->(0.9,0.9) crosses the horizontal wall only (the short wall ends at x=0.9: touching)
    assert counts[1].tolist() == [1, 1]
    assert counts[2].tolist() == [0, 2]
    # (0.8,0.05) -> (0.9,0.9) crosses the short wall at y=0.1 and the horizontal one
    assert counts[3, 0] == 2


def test_touching_an_endpoint_is_not_a_crossing():
    walls = torch.tensor([[0.5, 0.5, 0.5, 1.0]], dtype=torch.float64)
    counts = count_crossings(torch.tensor([[0.0, 0.5]]), torch.tensor([[1.0, 0.5]]), walls)
    assert counts.item() == 0


@pytest.mark.parametrize("name", ["map1", "map2"])
def test_lattice_counts_equal_direct_counts(name):
    plan = load_map(name)
    lattice = crossing_lattice(plan, step=0.01)
    gen = torch.Generator().manual_seed(1)
    idx = torch.randint(len(lattice), (200,), generator=gen)
    gx, gy = np.meshgrid(lattice.xs, lattice.ys)
    exact_points = torch.tensor(np.stack([gx.ravel(), gy.ravel()], 1))[idx]
    direct = count_crossings(exact_points, plan.sites, plan.walls)
    assert torch.equal(direct, lattice.counts[idx].short())
    assert lattice.counts.max() > 3  # the maps do have walls in the way


def test_lattice_for_arbitrary_beacons_and_is_cached():
    plan = box_plan([[0.5, 0.0, 0.5, 1.0]], {"nx": 2, "ny": 2})
    beacons = np.array([[0.25, 0.5], [0.75, 0.5]])
    lattice = crossing_lattice(plan, step=0.1, sites=beacons)
    left = lattice.points[:, 0] < 0.5
    assert (lattice.counts[left, 0] == 0).all() and (lattice.counts[left, 1] == 1).all()
    assert crossing_lattice(plan, step=0.1, sites=beacons) is lattice


@settings(max_examples=25, deadline=None, derandomize=True)
@given(walls=st.lists(st.tuples(coord, coord, coord, coord).filter(lambda w: abs(w[0] - w[2]) + abs(w[1] - w[3]) > 0.01),
                      min_size=1, max_size=8),
       sites=st.lists(st.tuples(coord, coord), min_size=1, max_size=5))
def test_lattice_agrees_with_the_direct_test_on_random_plans(walls, sites):
    plan = from_dict({"name": "h", "width": 1, "height": 1, "walls": [list(w) for w in walls],
                      "sites": [list(s) for s in sites]})
    lattice = crossing_lattice(plan, step=0.0437)  # off-grid step: no lattice point on a wall coordinate
    gx, gy = np.meshgrid(lattice.xs, lattice.ys)
    pts = torch.tensor(np.stack([gx.ravel(), gy.ravel()], 1))
    direct = count_crossings(pts, plan.sites, plan.walls)
    mismatch = (direct != lattice.counts.short()).float().mean().item()
    assert mismatch == 0.0
