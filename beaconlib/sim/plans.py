"""Office-like floor plans drawn from stated distributions, seeded: plans no method was tuned on.

``office_plan(seed)`` draws, with ``numpy.random.default_rng(seed)``:

- the floor: width uniform in [0.8, 1.0], height uniform in [0.5, 0.7] (map units, the
  built-in maps' scale), its outer walls;
- one corridor along the long side, its centre line uniform in the middle 40 % of the
  height and its width uniform in [0.08, 0.14];
- rooms on each side of the corridor: room widths uniform in [0.12, 0.3] until the side
  is filled (the last room takes what is left when it is under 0.12); walls between rooms,
  and the corridor wall of each room with one door, its width uniform in [0.04, 0.07] and
  its position uniform along the room;
- on each side, with probability 0.5, one room split in two by a wall across it, parallel
  to the corridor, with a door of the same distribution;
- candidate sites on a 25 x 25 grid (as map 1 and map 2).

Walls are segments ``[x1, y1, x2, y2]``; a door is a gap in a wall."""

from __future__ import annotations

import numpy as np

from beaconlib.sim.maps import FloorPlan, grid_sites

SITES = (25, 25)


def _wall_with_door(a: float, b: float, at: float, horizontal: bool, rng: np.random.Generator) -> list[list[float]]:
    """The wall from ``a`` to ``b`` along x (``horizontal``) or y at ``at``, with one door."""
    door = rng.uniform(0.04, 0.07)
    if b - a <= door + 0.02:
        return []
    start = rng.uniform(a + 0.01, b - door - 0.01)
    pieces = [(a, start), (start + door, b)]
    return [[p, at, q, at] if horizontal else [at, p, at, q] for p, q in pieces if q - p > 1e-9]


def office_plan(seed: int, name: str | None = None) -> FloorPlan:
    """An office floor plan drawn from the module's distributions with ``seed``."""
    rng = np.random.default_rng(seed)
    w, h = rng.uniform(0.8, 1.0), rng.uniform(0.5, 0.7)
    walls: list[list[float]] = [[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]]
    centre = rng.uniform(0.3 * h, 0.7 * h)
    half = rng.uniform(0.08, 0.14) / 2
    low, high = centre - half, centre + half
    for side, (y0, y1, corridor_y) in enumerate(((0.0, low, low), (high, h, high))):
        x = 0.0
        rooms = []
        while x < w - 1e-9:
            width = rng.uniform(0.12, 0.3)
            if w - (x + width) < 0.12:
                width = w - x
            rooms.append((x, x + width))
            x += width
        for i, (a, b) in enumerate(rooms):
            walls += _wall_with_door(a, b, corridor_y, True, rng)
            if i:
                walls.append([a, y0, a, y1])
        if rng.random() < 0.5 and rooms:
            a, b = rooms[int(rng.integers(len(rooms)))]
            middle = (y0 + y1) / 2
            walls += _wall_with_door(a, b, middle, True, rng)
        del side
    return FloorPlan(name or f"office-{seed}", float(w), float(h), np.array(walls, dtype=np.float64),
                     grid_sites(float(w), float(h), *SITES), site_grid=SITES)
