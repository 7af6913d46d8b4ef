"""Fingerprint samples (channel powers at known positions) drawn from the RF model."""

from __future__ import annotations

import numpy as np
import torch

from beaconlib import interrupt
from beaconlib.sim.geometry import count_crossings, crossing_eps, crossing_lattice
from beaconlib.sim.layouts import Placement
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel


def grid_fingerprints(
    plan: FloorPlan, rf: RFModel, placement: Placement, step: float, draws: int,
    generator: torch.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Powers on a dense grid (cell centres ``step`` apart), ``draws`` noisy draws each:
    returns features (P * draws, C) and positions (P * draws, 2). The (P, beacons)
    amplitudes are computed once and each draw is simulated from them in turn, so memory
    does not grow with ``draws`` (the default database is 8 draws of a
    0.003 lattice, 333 x 233 points on map1)."""
    lattice = crossing_lattice(plan, step, sites=placement.positions)
    sites = torch.as_tensor(placement.positions, dtype=torch.float32)
    amps = rf.amplitude_table(lattice.points, sites, lattice.counts)
    assignment = placement.assignment()
    parts = []
    for _ in range(draws):
        interrupt.check()
        parts.append(rf.powers(amps, assignment, generator))
    powers = torch.cat(parts)
    return powers.numpy(), lattice.points.repeat(draws, 1).numpy()


def random_fingerprints(
    plan: FloorPlan, rf: RFModel, placement: Placement, count: int, generator: torch.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Powers at ``count`` uniformly random positions (exact crossings, one draw each)."""
    u = torch.rand((count, 2), generator=generator, dtype=torch.float64)
    points = u * torch.tensor([plan.width, plan.height], dtype=torch.float64)
    sites = torch.as_tensor(placement.positions, dtype=torch.float64)
    counts = count_crossings(points, sites, plan.walls, crossing_eps(plan))
    amps = rf.amplitude_table(points.float(), sites.float(), counts)
    powers = rf.powers(amps, placement.assignment(), generator)
    return powers.numpy(), points.float().numpy()
