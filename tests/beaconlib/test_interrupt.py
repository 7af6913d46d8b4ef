"""Cooperative interruption: ``stop_when`` / ``check`` and the long builds that poll them."""

import threading
import time

import numpy as np
import pytest
import torch

from beaconlib import Cancelled as ReExported
from beaconlib import interrupt
from beaconlib.errors import Cancelled
from beaconlib.experiments import run_experiment
from beaconlib.sim.geometry import count_crossings, crossing_lattice
from beaconlib.sim.maps import FloorPlan, grid_sites, load_map
from beaconlib.specs import parse_spec


def test_cancelled_lives_in_errors_and_the_facade_exports_it():
    assert ReExported is Cancelled
    assert Cancelled().state is None and Cancelled({"iteration": 3}).state == {"iteration": 3}


def test_check_is_a_no_op_without_a_predicate():
    interrupt.check()
    assert not interrupt.stop_requested()
    started = time.process_time()  # CPU time: a busy machine does not make the call dearer
    for _ in range(100_000):
        interrupt.check()
    assert time.process_time() - started < 1.0  # ~100 ns a call


def test_check_raises_cancelled_without_state_once_the_predicate_is_true():
    flag = {"stop": False}
    with interrupt.stop_when(lambda: flag["stop"], interval=0):
        interrupt.check()
        flag["stop"] = True
        with pytest.raises(Cancelled) as info:
            interrupt.check()
        assert info.value.state is None
    interrupt.check()  # the block is left: no predicate any more


def test_predicate_calls_are_rate_limited():
    calls = []
    with interrupt.stop_when(lambda: calls.append(time.monotonic()) and False, interval=0.05):
        started = time.monotonic()
        while time.monotonic() - started < 0.3:
            interrupt.check()
    assert 2 <= len(calls) <= 8  # ~0.3 s / 0.05 s, never once per check
    # polls are >= 0.05 s apart on the clock read before each (the predicate reads its own later)
    assert all(b - a >= 0.04 for a, b in zip(calls, calls[1:], strict=False))


def test_nested_blocks_all_apply_and_leaving_one_restores_the_outer():
    outer, inner = {"stop": False}, {"stop": False}
    with interrupt.stop_when(lambda: outer["stop"], interval=0):
        with interrupt.stop_when(lambda: inner["stop"], interval=0):
            interrupt.check()
        inner["stop"] = True  # the inner predicate is gone with its block
        interrupt.check()
        with interrupt.stop_when(lambda: False, interval=0):
            outer["stop"] = True  # the outer predicate still counts inside
            with pytest.raises(Cancelled):
                interrupt.check()
        outer["stop"] = False
        assert interrupt.stop_requested()  # a stop, once asked, holds for the block
    assert not interrupt.stop_requested()


def test_a_predicate_applies_to_its_own_thread_only():
    seen = {}

    def other():
        seen["stop"] = interrupt.stop_requested()

    with interrupt.stop_when(lambda: True):
        thread = threading.Thread(target=other)
        thread.start()
        thread.join()
        assert interrupt.stop_requested()
    assert seen["stop"] is False


# -- long builds on a large map --------------------------------------------------------------
@pytest.fixture(scope="module")
def big_plan():
    """10,000 short walls and 10,000 sites on a 1 x 0.7 map. Without a stop its builds run
    for minutes on two cores (measured: the crossing lattice at step 0.05 of the first 320
    sites 16 s, so ~8 minutes for all; the exact crossings of 20 points 2 minutes)."""
    rng = np.random.default_rng(0)
    start = rng.uniform([0, 0], [1.0, 0.7], size=(10_000, 2))
    angle = rng.uniform(0, np.pi, 10_000)
    end = np.clip(start + 0.05 * np.stack([np.cos(angle), np.sin(angle)], 1), [0, 0], [1.0, 0.7])
    return FloorPlan("big", 1.0, 0.7, np.hstack([start, end]), grid_sites(1.0, 0.7, 100, 100))


def stop_after(seconds: float):
    """A stop predicate that turns true ``seconds`` of CPU time into the build (this process's
    CPU time, all its threads: a busy machine slows the wall clock, not the work between two
    checks). ``fired`` holds the process CPU time of the first true answer."""
    started = time.process_time()

    def stop() -> bool:
        now = time.process_time()
        if now - started > seconds:
            stop.fired = min(getattr(stop, "fired", now), now)
            return True
        return False

    return stop


def assert_cancelled_soon(build):
    """The build stops within a few CPU-seconds of its stop being asked: a bound on the work
    done after the request, not on the wall clock, which on a loaded machine measures the
    other processes too."""
    stop = stop_after(0.5)
    with interrupt.stop_when(stop), pytest.raises(Cancelled):
        build()
    assert hasattr(stop, "fired"), "stopped before it was asked to"
    after = time.process_time() - stop.fired
    assert after < 4.5, f"{after:.2f} CPU-s of work after the stop was asked"


def test_crossing_lattice_build_stops_within_seconds(big_plan):
    assert_cancelled_soon(lambda: crossing_lattice(big_plan, 0.05))
    assert not big_plan._cache  # no half-built lattice is kept


def test_direct_crossing_counts_stop_within_seconds(big_plan):
    points = torch.rand((20, 2), dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    assert_cancelled_soon(lambda: count_crossings(points, big_plan.sites, big_plan.walls))


@pytest.mark.parametrize("inference", [
    {"kind": "learned"},
    {"kind": "kernel-svm", "svm": {"samples": 2000}},
])
def test_runs_on_the_large_map_stop_within_seconds(big_plan, inference):
    placement = {"kind": "learned"} if inference["kind"] == "learned" else \
        {"kind": "fixed", "layout": "grid", "count": 5000}
    spec = parse_spec({"preset": "smoke", "placement": placement, "inference": inference,
                       "training": {"lattice_step": 0.02}})
    assert_cancelled_soon(lambda: run_experiment(spec, plan=big_plan))


def test_a_long_selection_study_stops_within_seconds():
    spec = parse_spec({"kind": "beacon-selection", "selection": {"study": "fig3", "trials": 1_000_000}})
    assert_cancelled_soon(lambda: run_experiment(spec))


SMOKE = {
    "learned": {"preset": "smoke", "training": {"iterations": 20}},
    "knn": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
            "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.04}}},
    "kernel-svm": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                   "inference": {"kind": "kernel-svm", "svm": {"samples": 200, "discs_per_side": 3}}},
    "ranging": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "perimeter", "count": 8},
                "inference": {"kind": "ranging", "ranging": {"samples": 200}}},
    "fig3": {"kind": "beacon-selection", "selection": {"trials": 50}},
    "floorplan": {"kind": "beacon-selection", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                  "selection": {"study": "floorplan", "grid_step": 0.1}},
    "network-fine": {"kind": "network-localization", "network": {"base_sensors": 36, "unknown_per_side": 5}},
    "network-coarse": {"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 100, "unknown_per_side": 10, "sigma": 1.0, "tau": 0.0}},
}


@pytest.mark.parametrize("name", SMOKE)
def test_every_kind_of_run_honours_a_stop(name):
    with interrupt.stop_when(lambda: True), pytest.raises(Cancelled):
        run_experiment(parse_spec(SMOKE[name]))


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_training_stopped_by_a_predicate_hands_back_a_resumable_state():
    spec = parse_spec({"preset": "smoke", "training": {"iterations": 60, "log_every": 10}})
    seen = {"iteration": 0}

    def callback(kind, iteration, payload):
        seen["iteration"] = iteration

    with interrupt.stop_when(lambda: seen["iteration"] >= 20, interval=0), pytest.raises(Cancelled) as info:
        run_experiment(spec, callback=callback)
    state = info.value.state
    assert state is not None and state["iteration"] == 20  # stopped between two whole steps
    resumed = run_experiment(spec, resume=state)
    straight = run_experiment(spec)
    assert resumed["metrics"]["rmse"] == straight["metrics"]["rmse"]
    assert resumed["history"] == straight["history"]


def test_stopped_builds_leave_no_trace_on_later_runs():
    plan = load_map("map1")
    with interrupt.stop_when(lambda: True), pytest.raises(Cancelled):
        crossing_lattice(plan, 0.037)
    lattice = crossing_lattice(plan, 0.037)  # built in full once no stop is asked
    assert lattice.counts.shape == (lattice.nx * lattice.ny, plan.num_sites)
