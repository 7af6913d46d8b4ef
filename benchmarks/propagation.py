"""RF simulation cost per batch as a fraction of the training step, and the geometry set-up
time (exact crossing lattice) of map1..3."""

from __future__ import annotations

import dataclasses

import torch

import _common  # noqa: F401
from _common import best_seconds, report
from beaconlib.nbp.run import build_trainer
from beaconlib.sim.geometry import CrossingLattice
from beaconlib.sim.maps import load_map
from beaconlib.specs import parse_spec


def _simulate_with_backward(trainer, assignment):
    """The batch a step draws, and the backward of its powers to the assignment."""
    _, powers = trainer._simulate(assignment)
    powers.sum().backward()


def main():
    for name in ("map1", "map2", "map3"):
        plan = load_map(name)
        lattice = CrossingLattice(plan, step=0.004)
        report(f"geometry_setup_{name}", walls=len(plan.walls), lattice_points=len(lattice),
               seconds=lattice.setup_seconds, cache_mb=lattice.counts.numel() / 2**20)
    for preset, steps in (("paper", 10), ("quick", 100)):
        spec = parse_spec({"preset": preset, "training": {"iterations": 10**6}})
        tr = build_trainer(spec, load_map("map1"), torch.device("cpu"))
        step = best_seconds(tr.step, steps)
        assignment, _ = tr.layer(2.0, False)
        assignment = assignment.detach().requires_grad_(True)
        for phases in ("per-beacon", "per-channel"):
            tr.config = dataclasses.replace(tr.config, phases=phases)

            sim = best_seconds(lambda tr=tr, a=assignment: _simulate_with_backward(tr, a), steps)
            default = " (preset default)" if phases == spec.training.phases else ""
            report(f"propagation_{preset}_{phases}{default}", batch=spec.training.batch_size,
                   step_ms=step * 1e3, simulation_ms=sim * 1e3, fraction_of_step=sim / step)


if __name__ == "__main__":
    main()
