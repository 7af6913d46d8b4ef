from __future__ import annotations

import numpy as np
import pytest

from beaconlib.placement.information import objective_lattice, placement_bound
from beaconlib.placement.optimize import optimize
from beaconlib.sim.layouts import grid_layout, perimeter_layout, random_layout
from beaconlib.sim.maps import FloorPlan, grid_sites
from beaconlib.sim.propagation import RFModel

RF = RFModel()
# two rooms and a corridor: walls the bound must see
PLAN = FloorPlan("rooms", 1.0, 0.7, np.array([[0.5, 0.0, 0.5, 0.3], [0.5, 0.4, 0.5, 0.7], [0.0, 0.35, 0.3, 0.35]]),
                 grid_sites(1.0, 0.7, 12, 8), site_grid=(12, 8))


@pytest.fixture(scope="module")
def lattice():
    lat = objective_lattice(PLAN, 0.05, 0.025)
    return lat.points.numpy().astype(np.float64), lat.counts.numpy()


def _run(lattice, **kw):
    points, counts = lattice
    kw.setdefault("count", 6)
    return optimize(PLAN, RF, 3, points, counts, **kw)


def _bound(lattice, positions, channel, objective="a-optimal"):
    return placement_bound(PLAN, RF, positions, channel, 3, lattice[0], objective)


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_the_same_seed_gives_the_same_layout(lattice):
    a, b = _run(lattice, seed=3), _run(lattice, seed=3)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.channel, b.channel)
    assert a.value == b.value


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_the_reported_value_is_the_layouts_bound_and_beats_the_fixed_patterns(lattice):
    design = _run(lattice, count=8)
    assert len(design.positions) == 8 and design.locked == 0
    assert design.bound == pytest.approx(_bound(lattice, design.positions, design.channel), rel=1e-9)
    assert design.value > design.bound  # the expected error: the bound plus the far confusions
    for layout in (grid_layout(PLAN, 8, 3), perimeter_layout(PLAN, 8, 3), random_layout(PLAN, 8, 3, 0)):
        assert design.bound < 0.9 * _bound(lattice, layout.positions, layout.channel)


def test_swaps_only_lower_the_objective_and_each_greedy_step_takes_the_best_pair(lattice):
    for ambiguity in (True, False):
        design = _run(lattice, count=6, ambiguity=ambiguity)
        phase = np.array(design.trace["phase"])
        column = "expected" if ambiguity else "objective"  # what the swaps minimise
        values = np.array(design.trace[column], dtype=float)
        start = np.flatnonzero(phase == 0)[-1]  # the greedy layout the swaps start from
        swaps = values[start:]
        assert len(swaps) > 1 and (np.diff(swaps) < 0).all()
        assert np.isclose(swaps[-1], design.value)
    assert design.trace["beacons"][0] == 0 and max(design.trace["beacons"]) == 6
    assert len(design.gains) == 6
    # the first step, checked by brute force: no single beacon does better
    first = design.trace["objective"][1]
    for site in range(0, PLAN.num_sites, 7):
        for channel in range(3):
            assert first <= _bound(lattice, PLAN.sites[[site]], np.array([channel])) + 1e-12


def test_with_too_few_channels_another_beacon_can_only_hurt_and_the_trace_shows_it(lattice):
    # 3 channels, 6 beacons on this plan: every 6th beacon interferes more than it tells
    design = _run(lattice, count=6, swap_passes=0, lazy=False)
    values = design.trace["objective"]
    assert values[6] > values[5]  # the front shows where adding stops paying


def test_lazy_evaluation_is_within_one_percent_of_the_full_greedy_and_cheaper(lattice):
    lazy, full = _run(lattice, count=6, lazy=True, swap_passes=0), _run(lattice, count=6, lazy=False, swap_passes=0)
    assert lazy.value <= 1.01 * full.value
    assert lazy.evaluations < full.evaluations


@pytest.mark.parametrize("objective", ["d-optimal", "p75"])
def test_every_objective_is_minimised(lattice, objective):
    design = _run(lattice, count=6, objective=objective)
    grid = grid_layout(PLAN, 6, 3)
    assert design.bound == pytest.approx(_bound(lattice, design.positions, design.channel, objective), rel=1e-9)
    assert design.bound < _bound(lattice, grid.positions, grid.channel, objective)


def test_a_target_gets_the_fewest_beacons_that_meet_it(lattice):
    reference = _run(lattice, count=8, swap_passes=0)
    target = reference.front["objective"][5]  # what the greedy layout of 5 reaches
    design = _run(lattice, target=target, swap_passes=0)
    assert design.target_met and design.bound <= target
    assert len(design.positions) == 5  # 4 did not meet it (the front says so)
    assert design.front["objective"][4] > target
    unreachable = _run(lattice, target=1e-9, count=3)
    assert unreachable.target_met is False and len(unreachable.positions) == 3


def test_locked_beacons_never_move_and_the_engine_adds_around_them(lattice):
    locked = (np.array([[0.11, 0.13], [0.9, 0.6]]), np.array([0, 1]))
    design = _run(lattice, count=3, locked=locked)
    assert design.locked == 2 and len(design.positions) == 5
    np.testing.assert_array_equal(design.positions[:2], locked[0])
    np.testing.assert_array_equal(design.channel[:2], locked[1])
    alone = _bound(lattice, *locked)
    assert design.trace["objective"][0] == pytest.approx(alone)  # the locked ones alone, before any is added
    assert design.bound < alone and len(design.gains) == 3
    # the added sites are candidate sites that no locked beacon holds
    added = design.positions[2:]
    assert all(((PLAN.sites - p) ** 2).sum(1).min() < 1e-18 for p in added)


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_robust_swaps_lower_the_worst_single_failure(lattice):
    plain = _run(lattice, count=5, seed=1)
    robust = _run(lattice, count=5, seed=1, robust=True)

    def worst(design):
        return max(_bound(lattice, np.delete(design.positions, i, 0), np.delete(design.channel, i))
                   for i in range(len(design.positions)))

    assert robust.robust_value == pytest.approx(worst(robust), rel=1e-9)
    assert worst(robust) <= worst(plain) + 1e-12
    assert worst(plain) > plain.bound  # a beacon removed from an optimized layout raises the worst case


def test_the_ambiguity_aware_swaps_lower_the_expected_error_the_bound_alone_leaves(lattice):
    from beaconlib.placement.optimize import Engine

    plain = _run(lattice, count=6, ambiguity=False)
    aware = _run(lattice, count=6, ambiguity=True)
    # the expected error of the plain layout, measured the same way
    engine = Engine(PLAN, RF, 3, *lattice)
    for p, c in zip(plain.positions, plain.channel, strict=True):
        engine.add(int(PLAN.snap(p[None])[0]), int(c))
    engine.use_ambiguity()
    assert aware.value < engine.expected()
    assert aware.value >= aware.bound  # the bound is its lower part
