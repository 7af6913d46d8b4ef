"""RF simulation cost per batch as a fraction of the training step, and the geometry set-up
time (exact crossing lattice) of map1..3."""

from __future__ import annotations

import time

import torch

import _common  # noqa: F401
from _common import report
from beaconlib.geometry import CrossingLattice
from beaconlib.localization import build_trainer
from beaconlib.maps import load_map
from beaconlib.specs import parse_spec


def main():
    for name in ("map1", "map2", "map3"):
        plan = load_map(name)
        lattice = CrossingLattice(plan, step=0.004)
        report(f"geometry_setup_{name}", walls=len(plan.walls), lattice_points=len(lattice),
               seconds=lattice.setup_seconds, cache_mb=lattice.counts.numel() / 2**20)
    for preset, steps in (("paper", 5), ("quick", 50)):
        spec = parse_spec({"preset": preset, "training": {"iterations": 10**6}})
        tr = build_trainer(spec, load_map("map1"), torch.device("cpu"))
        tr.step()
        started = time.perf_counter()
        for _ in range(steps):
            tr.step()
        step = (time.perf_counter() - started) / steps
        assignment, _ = tr.layer(2.0, False)
        assignment = assignment.detach()
        started = time.perf_counter()
        for _ in range(steps):
            points, counts = tr._sample(spec.training.batch_size)
            amps = tr.rf.amplitudes_from(points, tr.sites, counts)
            tr.rf.powers(amps, assignment, tr.generator)
        sim = (time.perf_counter() - started) / steps
        report(f"propagation_{preset}", batch=spec.training.batch_size, step_ms=step * 1e3, simulation_ms=sim * 1e3,
               fraction_of_step=sim / step)


if __name__ == "__main__":
    main()
