"""Builds split into chunks (so that ``interrupt.check()`` runs between them) give the
one-piece results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from beaconlib.sim import geometry
from beaconlib.sim.geometry import (
    count_crossings,
    crossing_eps,
    crossing_lattice,
    lattice_crossings,
)
from beaconlib.sim.maps import from_dict, load_map
from tests.beaconlib.conftest import small_plan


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
    # (0.9,0.1)->(0.9,0.9) crosses the horizontal wall and touches the short wall's end (x=0.9):
    # both count; ->(0.1,0.1) runs along the short wall's line (the site is on it): not counted
    assert counts[1].tolist() == [2, 1]
    assert counts[2].tolist() == [0, 2]
    # (0.8,0.05) -> (0.9,0.9) crosses the short wall at y=0.1 and the horizontal one
    assert counts[3, 0] == 2


def test_a_ray_through_a_wall_end_point_crosses_it():
    walls = torch.tensor([[0.5, 0.5, 0.5, 1.0]], dtype=torch.float64)
    assert count_crossings(torch.tensor([[0.0, 0.5]]), torch.tensor([[1.0, 0.5]]), walls).item() == 1
    # and misses it a little more than eps past the end
    assert count_crossings(torch.tensor([[0.0, 0.4999998]]), torch.tensor([[1.0, 0.4999998]]), walls).item() == 0


def test_a_t_junction_counts_both_walls():
    walls = torch.tensor([[0.2, 0.5, 0.8, 0.5], [0.5, 0.5, 0.5, 0.9]], dtype=torch.float64)
    # the ray passes exactly through the junction (0.5, 0.5)
    assert count_crossings(torch.tensor([[0.3, 0.3]]), torch.tensor([[0.7, 0.7]]), walls).item() == 2


def test_a_receiver_a_fraction_of_a_millimetre_from_a_wall_counts_it():
    """A receiver 4e-4 of the map beyond a 0.075-long wall crosses it (an area tolerance of 1e-4
    on the orientation products once counted that receiver as on the line); within eps of
    the line, on either side, it counts as reaching the wall."""
    walls = torch.tensor([[0.4, 0.2, 0.4, 0.275]], dtype=torch.float64)
    site = torch.tensor([[0.6, 0.24]])
    for gap, expected in ((4e-4, 0), (5e-8, 1), (0.0, 1), (-4e-4, 1)):  # receiver left of the wall: crossed
        receiver = torch.tensor([[0.4 + gap, 0.24]])
        assert count_crossings(receiver, site, walls).item() == expected, gap


def reference_counts(points: np.ndarray, sites: np.ndarray, walls: np.ndarray, eps: float) -> np.ndarray:
    """An independent routine, as the reference code states it: the intersection of the two
    lines lies inside both closed segments (bounding boxes widened by eps); parallel lines
    never cross."""
    p, s = points[:, None, None, :], sites[None, :, None, :]
    a, b = walls[None, None, :, :2], walls[None, None, :, 2:]
    d, e, ap = s - p, b - a, a - p
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ap[..., 0] * e[..., 1] - ap[..., 1] * e[..., 0]) / denom
    ix, iy = p[..., 0] + t * d[..., 0], p[..., 1] + t * d[..., 1]

    def inside(u, v):
        lo, hi = np.minimum(u, v) - eps, np.maximum(u, v) + eps
        return (lo[..., 0] <= ix) & (ix <= hi[..., 0]) & (lo[..., 1] <= iy) & (iy <= hi[..., 1])

    return ((np.abs(denom) > 1e-15) & inside(p, s) & inside(a, b)).sum(-1)


@pytest.mark.parametrize("name", ["map1", "map2", pytest.param("map3", marks=pytest.mark.slow)])
def test_crossings_follow_the_reference_convention_on_the_built_in_maps(name):
    plan = load_map(name)
    points = np.random.default_rng(0).uniform([0, 0], [plan.width, plan.height], (100, 2))
    ours = count_crossings(torch.tensor(points), plan.sites, plan.walls, crossing_eps(plan)).numpy()
    ref = np.concatenate([reference_counts(points[i:i + 25], np.asarray(plan.sites), np.asarray(plan.walls),
                                           crossing_eps(plan)) for i in range(0, len(points), 25)])
    assert np.array_equal(ours, ref)
    assert ours.max() > 3


def test_the_tolerance_scales_with_the_map():
    """A map drawn in metres (50 wide) counts the same walls as the same map in map units."""
    plan = load_map("map1")
    scaled = from_dict(
        {
            "name": "m",
            "width": plan.width * 50,
            "height": plan.height * 50,
            "walls": (np.asarray(plan.walls) * 50).tolist(),
            "sites": (np.asarray(plan.sites) * 50).tolist(),
        }
    )
    points = np.random.default_rng(3).uniform([0, 0], [plan.width, plan.height], (40, 2))
    assert crossing_eps(scaled) == pytest.approx(50 * crossing_eps(plan))
    small = count_crossings(torch.tensor(points), plan.sites, plan.walls, crossing_eps(plan))
    big = count_crossings(torch.tensor(points * 50), scaled.sites, scaled.walls, crossing_eps(scaled))
    assert torch.equal(small, big)


@pytest.mark.parametrize("name", ["small", pytest.param("map1", marks=pytest.mark.slow),
                                  pytest.param("map2", marks=pytest.mark.slow)])
def test_lattice_counts_equal_direct_counts(name):
    plan = small_plan() if name == "small" else load_map(name)
    lattice = crossing_lattice(plan, step=0.01)
    gen = torch.Generator().manual_seed(1)
    idx = torch.randint(len(lattice), (200,), generator=gen)
    gx, gy = np.meshgrid(lattice.xs, lattice.ys)
    exact_points = torch.tensor(np.stack([gx.ravel(), gy.ravel()], 1))[idx]
    direct = count_crossings(exact_points, plan.sites, plan.walls, crossing_eps(plan))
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
@given(
    walls=st.lists(
        st.tuples(coord, coord, coord, coord).filter(lambda w: abs(w[0] - w[2]) + abs(w[1] - w[3]) > 0.01),
        min_size=1,
        max_size=8,
    ),
    sites=st.lists(st.tuples(coord, coord), min_size=1, max_size=5),
)
def test_lattice_agrees_with_the_direct_test_on_random_plans(walls, sites):
    plan = from_dict({"name": "h", "width": 1, "height": 1, "walls": [list(w) for w in walls],
                      "sites": [list(s) for s in sites]})
    lattice = crossing_lattice(plan, step=0.0437)  # off-grid step: no lattice point on a wall coordinate
    gx, gy = np.meshgrid(lattice.xs, lattice.ys)
    pts = torch.tensor(np.stack([gx.ravel(), gy.ravel()], 1))
    direct = count_crossings(pts, plan.sites, plan.walls, crossing_eps(plan))
    mismatch = (direct != lattice.counts.short()).float().mean().item()
    assert mismatch == 0.0
