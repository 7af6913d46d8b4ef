"""A synthetic survey drawn from a known model, for the fit, the methods and the runner:
an L-shaped 20 m x 15 m floor with a few walls, transmitters at known places, readings
``P0 - 10 n log10(max(d, 1)) - W walls + N(0, sigma)`` with optional outliers and readings
missing completely at random."""

from __future__ import annotations

import numpy as np
import pytest

from beaconlib.sim.maps import FloorPlan, from_dict, grid_sites
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import distances, wall_counts

TRUE = {"p0_dbm": -45.0, "n": 2.2, "wall_db": 4.0, "sigma_db": 3.0}
WIDTH, HEIGHT = 20.0, 15.0
TRANSMITTERS = np.array([[1.0, 1.0], [19.0, 1.0], [19.0, 14.0], [1.0, 14.0], [10.0, 7.5], [10.0, 1.0]])


def synthetic_plan() -> FloorPlan:
    walls = [[8.0, 0.0, 8.0, 6.0], [12.0, 9.0, 12.0, 15.0], [0.0, 10.0, 6.0, 10.0], [14.0, 5.0, 20.0, 5.0]]
    return from_dict({"name": "synthetic", "width": WIDTH, "height": HEIGHT, "walls": walls,
                      "sites": np.asarray(grid_sites(WIDTH, HEIGHT, 6, 5)).tolist()})


def synthetic_survey(seed: int = 0, points: int = 300, *, plan: FloorPlan | None = None, outliers: float = 0.0,
                     outlier_db: float = 20.0, one_sided: bool = False, missing: float = 0.1,
                     per_transmitter: dict | None = None, groups: tuple[str, ...] = ("day1", "day2"),
                     true: dict | None = None) -> Survey:
    """``points`` uniform points (a group each, in turn) with readings from ``TRANSMITTERS``;
    ``outliers``: the fraction of readings moved by +-outlier_db (only - with ``one_sided``);
    ``per_transmitter``: {"p0_dbm": (T,), "n": (T,)} overriding the shared values."""
    true = {**TRUE, **(true or {})}
    plan = plan if plan is not None else synthetic_plan()
    rng = np.random.default_rng(seed)
    xy = rng.uniform([0.3, 0.3], [WIDTH - 0.3, HEIGHT - 0.3], size=(points, 2))
    t = len(TRANSMITTERS)
    p0 = np.full(t, true["p0_dbm"]) if not per_transmitter else np.asarray(per_transmitter["p0_dbm"])
    n = np.full(t, true["n"]) if not per_transmitter else np.asarray(per_transmitter["n"])
    bare = Survey([f"tx{i}" for i in range(t)], TRANSMITTERS, None, None, xy, None, None,
                  np.array(["g"] * points, dtype=object), np.full((points, t), -50.0))
    d = np.maximum(distances(bare, xy), 1.0)
    rssi = p0[None] - 10 * n[None] * np.log10(d) - true["wall_db"] * wall_counts(plan, xy, TRANSMITTERS)
    rssi = rssi + rng.normal(0, true["sigma_db"], rssi.shape)
    bad = rng.random(rssi.shape) < outliers
    sign = -1.0 if one_sided else rng.choice([-1.0, 1.0], rssi.shape)
    rssi = np.where(bad, rssi + sign * outlier_db, rssi)
    rssi = np.where(rng.random(rssi.shape) < missing, np.nan, np.clip(rssi, -129.0, -1.0))
    group = np.array([groups[i % len(groups)] for i in range(points)], dtype=object)
    return Survey(bare.transmitters, TRANSMITTERS, None, None, xy, None, None, group, rssi)


@pytest.fixture(scope="session")
def survey_plan() -> FloorPlan:
    return synthetic_plan()


@pytest.fixture(scope="session")
def survey() -> Survey:
    return synthetic_survey(0, points=400)


# -- a building of several floors (no walls: the floors are what is tested) -----------------
FLOOR_HEIGHT = 4.0  # metres from floor to floor
FLOOR_TRUE = {"p0_dbm": -40.0, "n": 2.0, "floor_db": 15.0, "sigma_db": 3.0}
FLOOR_TX_XY = np.array([[3.0, 3.0], [17.0, 3.0], [10.0, 12.0]])  # on each floor that has transmitters


def multi_floor_survey(seed: int = 0, points: int = 120, *, floors: int = 3, empty: tuple[int, ...] = (),
                       true: dict | None = None, groups: tuple[str, ...] = ("day1", "day2")) -> Survey:
    """``points`` uniform points per floor of a 20 m x 15 m building of ``floors`` floors
    (``FLOOR_HEIGHT`` apart; receivers 1 m above their floor, transmitters 2.5 m), with
    ``FLOOR_TX_XY`` on every floor but those in ``empty``; readings from the 3-D distance
    and ``floor_db`` per floor crossed, ``sigma_db`` noise, below -100 dBm not heard."""
    true = {**FLOOR_TRUE, **(true or {})}
    rng = np.random.default_rng(seed)
    on = [f for f in range(floors) if f not in empty]
    txy = np.vstack([FLOOR_TX_XY] * len(on))
    tfloor = np.repeat(np.array(on, dtype=np.float64), len(FLOOR_TX_XY))
    tz = tfloor * FLOOR_HEIGHT + 2.5
    xy = rng.uniform([0.3, 0.3], [WIDTH - 0.3, HEIGHT - 0.3], size=(points * floors, 2))
    floor = np.repeat(np.arange(floors, dtype=np.float64), points)
    z = floor * FLOOR_HEIGHT + 1.0
    d = np.sqrt(((xy[:, None] - txy[None]) ** 2).sum(-1) + (z[:, None] - tz[None]) ** 2)
    rssi = (true["p0_dbm"] - 10 * true["n"] * np.log10(np.maximum(d, 1.0))
            - true["floor_db"] * np.abs(floor[:, None] - tfloor[None]) + rng.normal(0, true["sigma_db"], d.shape))
    rssi = np.where(rssi < -100.0, np.nan, np.clip(rssi, -129.0, -1.0))
    group = np.array([groups[i % len(groups)] for i in range(len(xy))], dtype=object)
    return Survey([f"ap{i}" for i in range(len(txy))], txy, tz, tfloor, xy, z, floor, group, rssi)
