"""Fixture maps for unit tests: small enough that a test takes a fraction of a second,
with walls in every direction and a site grid, so that the code paths of the built-in maps
(hundreds of walls, 625 sites) are exercised at a hundredth of the cost. Tests on the
built-in maps themselves stay, marked ``slow``."""

from __future__ import annotations

import numpy as np
import pytest

from beaconlib.sim.maps import FloorPlan, from_dict, grid_sites, load_map


def small_plan(walls: int = 24, side: int = 8, seed: int = 0) -> FloorPlan:
    """A 1 x 0.7 map with ``walls`` random walls (0.05-0.3 long, any angle) and a
    ``side`` x ``side`` site grid."""
    rng = np.random.default_rng(seed)
    start = rng.uniform([0.0, 0.0], [1.0, 0.7], size=(walls, 2))
    angle, length = rng.uniform(0, np.pi, walls), rng.uniform(0.05, 0.3, walls)
    end = np.clip(start + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1), 0, [1.0, 0.7])
    sites = grid_sites(1.0, 0.7, side, side)
    return from_dict({"name": "small", "width": 1.0, "height": 0.7,
                      "walls": np.hstack([start, end]).round(4).tolist(), "sites": np.asarray(sites).tolist()})


@pytest.fixture(scope="module", params=["small", pytest.param("map3", marks=pytest.mark.slow)])
def plan(request) -> FloorPlan:
    """The small fixture map, and map3 (237 walls) as the slow variant."""
    return small_plan() if request.param == "small" else load_map("map3")
