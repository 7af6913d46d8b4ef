from __future__ import annotations

import numpy as np
import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.sim import maps
from beaconlib.sim.layouts import handcrafted_layouts, make_placement
from beaconlib.sim.maps import load_map


def test_snap_in_chunks(plan, monkeypatch):
    points = np.random.default_rng(5).uniform(0, 0.7, (2000, 2))
    whole = plan.snap(points)
    monkeypatch.setattr(maps, "_SNAP_CHUNK_ELEMENTS", 1000)
    assert np.array_equal(plan.snap(points), whole)
    d2 = ((points[:, None] - plan.sites[None]) ** 2).sum(-1)
    assert np.array_equal(whole, d2.argmin(1))


def test_every_handcrafted_layout_loads():
    plan = load_map("map1")
    layouts = handcrafted_layouts()
    assert len(layouts) == 13
    for name, entry in layouts.items():
        p = make_placement(plan, layout=f"nbp:{name}", channels=entry["channels"])
        assert len(p) == entry["num_beacons"]
    assert len(make_placement(plan, layout="nbp:beacon9", channels=8)) == 544


def test_generators_and_snap():
    plan = load_map("map1")
    assert len(make_placement(plan, layout="grid", channels=8, count=24)) == 24
    per = make_placement(plan, layout="perimeter", channels=4, count=12)
    assert len(per) == 12 and sorted(set(per.channel.tolist())) == [0, 1, 2, 3]
    rnd = make_placement(plan, layout="random", channels=8, count=30, seed=4)
    assert len(rnd) == 30
    explicit = make_placement(plan, layout=None, channels=2, beacons=[{"x": 0.1, "y": 0.1, "channel": 1}], snap=True)
    assert explicit.positions[0].tolist() in plan.sites.tolist()
    with pytest.raises(BeaconLabError, match="channels"):
        make_placement(plan, layout="nbp:beacon9", channels=4)
    with pytest.raises(BeaconLabError, match="placement.beacons.0.channel"):
        make_placement(plan, layout=None, channels=2, beacons=[{"x": 0.1, "y": 0.1, "channel": 5}])
