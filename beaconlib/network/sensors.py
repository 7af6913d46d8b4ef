"""Sensor layouts and the coarse region of seed 003's network localization (numpy only,
so that ``beaconlib.runnable`` can check a network spec without scikit-learn)."""

from __future__ import annotations

import numpy as np

from beaconlib.errors import BeaconLabError

H1 = np.array([[2.0, -1.0], [-1.0, 1.0]])
H2 = np.array([[2.0, 1.0], [1.0, 1.0]])


def base_grid(n: int, size: float, layout: str = "cell-centres", offset=None) -> np.ndarray:
    """n base sensors on an exact sqrt(n) x sqrt(n) grid: at the centres of the grid's cells
    (``"cell-centres"``, 1, 3, ..., 9 on a 10-wide field for n = 25), or from edge to edge of
    the field (``"field-edges"``, 0, 2.5, ..., 10). ``offset`` (cell-centres only): where in
    its cell each sensor sits, in spacings, one number or (x, y); None: 0.5, the centre
    (0: 0, 2, ..., 8)."""
    side = int(round(np.sqrt(n)))
    if side * side != n:
        raise BeaconLabError("network.base_sensors", "must be a perfect square (grid layout)")
    if layout == "field-edges":
        if offset is not None:
            raise BeaconLabError("network.base_offset", "applies to the cell-centres grid only")
        g = np.linspace(0.0, size, side)
        gx, gy = np.meshgrid(g, g)
        return np.stack([gx.ravel(), gy.ravel()], 1)
    if offset is None:
        return unit_grid(side, size)
    ox, oy = np.broadcast_to(np.asarray(offset, dtype=np.float64), (2,))
    gx, gy = np.meshgrid((np.arange(side) + ox) * size / side, (np.arange(side) + oy) * size / side)
    return np.stack([gx.ravel(), gy.ravel()], 1)


def base_noise(n: int, size: float) -> float:
    """Sec. 5.2's perturbation of the base grid: N(0, L / (2 sqrt n)) (a standard deviation)."""
    return size / (2 * np.sqrt(n))


def perturbed_grid(n: int, size: float, rng: np.random.Generator, std: float | None = None,
                   layout: str = "cell-centres", offset=None) -> np.ndarray:
    """The base grid, each sensor moved by N(0, std) in x and y (``std`` None: Sec. 5.2's
    L / (2 sqrt n)); ``std`` 0 gives the exact grid and draws nothing from ``rng``."""
    pts = base_grid(n, size, layout, offset)
    std = base_noise(n, size) if std is None else std
    return pts + rng.normal(0.0, std, size=pts.shape) if std > 0 else pts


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


def base_positions(study: str, n: int, size: float, rng: np.random.Generator, std: float | None = None,
                   layout: str = "cell-centres", offset=None) -> np.ndarray:
    """The simulated base sensors as the paper places them: the exact grid in the coarse
    study (Sec. 5.1), the grid perturbed by N(0, L / (2 sqrt n)) in the fine-grained study
    (Sec. 5.2); ``std`` given overrides the perturbation of either."""
    if std is None:
        std = 0.0 if study == "coarse" else base_noise(n, size)
    return perturbed_grid(n, size, rng, std, layout, offset)
