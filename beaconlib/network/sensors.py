"""Sensor layouts and the coarse region of seed 003's network localization (numpy only,
so that ``beaconlib.runnable`` can check a network spec without scikit-learn)."""

from __future__ import annotations

import numpy as np

from beaconlib.errors import BeaconLabError

H1 = np.array([[2.0, -1.0], [-1.0, 1.0]])
H2 = np.array([[2.0, 1.0], [1.0, 1.0]])


def perturbed_grid(n: int, size: float, rng: np.random.Generator) -> np.ndarray:
    side = int(round(np.sqrt(n)))
    if side * side != n:
        raise BeaconLabError("network.base_sensors", "must be a perfect square (grid layout)")
    g = (np.arange(side) + 0.5) * size / side
    gx, gy = np.meshgrid(g, g)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    return pts + rng.normal(0.0, size / (2 * np.sqrt(n)), size=pts.shape)


def unit_grid(per_side: int, size: float) -> np.ndarray:
    g = (np.arange(per_side) + 0.5) * size / per_side
    gx, gy = np.meshgrid(g, g)
    return np.stack([gx.ravel(), gy.ravel()], 1)


def in_region(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Sec. 5.1's region: inside both ellipses (x - v)^T H (x - v) <= R."""
    d = points - centre
    return (np.einsum("ni,ij,nj->n", d, H1, d) <= radius) & (np.einsum("ni,ij,nj->n", d, H2, d) <= radius)


def region_centre(field_size: float, base: np.ndarray | None = None) -> np.ndarray:
    """The coarse region's centre: the middle of the simulated field, or for measured data
    (``base`` positions given) the middle of the base sensors' bounding box."""
    if base is None:
        return np.full(2, field_size / 2)
    return (base.min(0) + base.max(0)) / 2
