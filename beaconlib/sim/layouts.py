"""Fixed beacon placements: the hand-crafted NBP layouts, generators and explicit lists."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING

import numpy as np

from beaconlib.errors import BeaconLabError
from beaconlib.sim.maps import FloorPlan
from beaconlib.specs import ExperimentSpec

if TYPE_CHECKING:
    import torch

GENERATORS = ("grid", "perimeter", "random")


@dataclass(frozen=True, eq=False)
class Placement:
    """Beacons at ``positions`` (B, 2) on 0-based ``channel`` (B,) out of ``channels``."""

    positions: np.ndarray
    channel: np.ndarray
    channels: int

    def __len__(self) -> int:
        return len(self.positions)

    def assignment(self) -> torch.Tensor:
        """(B, C) one-hot channel assignment."""
        import torch  # here: the service reads layouts and never needs torch (~250 MB, 2 s)

        return torch.nn.functional.one_hot(torch.as_tensor(self.channel, dtype=torch.long), self.channels).float()

    def to_dict(self) -> dict:
        return {
            "channels": self.channels,
            "beacons": [
                {"x": float(x), "y": float(y), "channel": int(c)}
                for (x, y), c in zip(self.positions, self.channel, strict=True)
            ],
        }


@cache
def handcrafted_layouts() -> dict:
    text = resources.files("beaconlib.data").joinpath("handcrafted_placements.json").read_text()
    return json.loads(text)


def from_beacons(beacons: list[dict], channels: int, field: str = "placement.beacons") -> Placement:
    if not beacons:
        raise BeaconLabError(field, "at least one beacon is needed")
    pos, chan = [], []
    for i, b in enumerate(beacons):
        x, y, c = b["x"], b["y"], b["channel"]
        if not (math.isfinite(x) and math.isfinite(y)):
            raise BeaconLabError(f"{field}.{i}", "coordinates must be finite")
        if not 0 <= c < channels:
            raise BeaconLabError(f"{field}.{i}.channel", f"must be in [0, {channels - 1}], got {c}")
        pos.append((x, y))
        chan.append(c)
    return Placement(np.array(pos, dtype=np.float64), np.array(chan, dtype=np.int64), channels)


def _check_inside(plan: FloorPlan, placement: Placement, field: str) -> None:
    p = placement.positions
    out = (p[:, 0] < 0) | (p[:, 0] > plan.width) | (p[:, 1] < 0) | (p[:, 1] > plan.height)
    if out.any():
        i = int(np.argmax(out))
        raise BeaconLabError(f"{field}.{i}", f"beacon {p[i].tolist()} lies outside the map")


def grid_layout(plan: FloorPlan, count: int, channels: int) -> Placement:
    """About ``count`` beacons on a regular grid with the map's aspect, channels round-robin
    in a pattern that keeps same-channel neighbours apart."""
    nx = max(1, round(math.sqrt(count * plan.width / plan.height)))
    ny = max(1, math.ceil(count / nx))
    xs = (np.arange(nx) + 0.5) * plan.width / nx
    ys = (np.arange(ny) + 0.5) * plan.height / ny
    gx, gy = np.meshgrid(xs, ys)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    pos = np.stack([gx.ravel(), gy.ravel()], 1)[:count]
    chan = ((ix + 3 * iy) % channels).ravel()[:count]
    return Placement(pos, chan, channels)


def perimeter_layout(plan: FloorPlan, count: int, channels: int, inset: float = 0.02) -> Placement:
    """``count`` beacons evenly spaced along the map's boundary, ``inset`` inside it."""
    w, h = plan.width - 2 * inset, plan.height - 2 * inset
    total = 2 * (w + h)
    s = (np.arange(count) + 0.5) * total / count
    pts = []
    for d in s:
        if d < w:
            pts.append((inset + d, inset))
        elif d < w + h:
            pts.append((inset + w, inset + d - w))
        elif d < 2 * w + h:
            pts.append((inset + w - (d - w - h), inset + h))
        else:
            pts.append((inset, inset + h - (d - 2 * w - h)))
    return Placement(np.array(pts), np.arange(count) % channels, channels)


def random_layout(plan: FloorPlan, count: int, channels: int, seed: int) -> Placement:
    """``count`` distinct candidate sites drawn uniformly, random channels."""
    rng = np.random.default_rng(seed)
    count = min(count, plan.num_sites)
    idx = rng.choice(plan.num_sites, size=count, replace=False)
    return Placement(plan.sites[idx].copy(), rng.integers(0, channels, size=count), channels)


def snap_to_sites(plan: FloorPlan, placement: Placement) -> Placement:
    """Move each beacon to its nearest candidate site; one beacon per site (first wins)."""
    idx = plan.snap(placement.positions)
    _, first = np.unique(idx, return_index=True)
    first.sort()
    return Placement(plan.sites[idx[first]].copy(), placement.channel[first], placement.channels)


def make_placement(
    plan: FloorPlan,
    *,
    layout: str | None,
    channels: int,
    beacons: list[dict] | None = None,
    count: int | None = None,
    snap: bool = False,
    seed: int = 0,
) -> Placement:
    """Resolve a fixed placement of the spec: ``nbp:<name>``, ``grid``, ``perimeter``,
    ``random`` (with ``count``) or an explicit ``beacons`` list."""
    if beacons is not None:
        placement = from_beacons(beacons, channels)
    elif layout is None:
        raise BeaconLabError("placement.layout", "a fixed placement needs a layout or beacons")
    elif layout.startswith("nbp:"):
        layouts = handcrafted_layouts()
        key = layout[4:]
        if key not in layouts:
            raise BeaconLabError("placement.layout", f"unknown NBP layout {key!r}; one of {sorted(layouts)}")
        entry = layouts[key]
        if entry["channels"] != channels:
            raise BeaconLabError(
                "channels", f"layout {layout} uses {entry['channels']} channels, the spec says {channels}"
            )
        placement = from_beacons(entry["beacons"], channels, field="placement.layout")
    elif layout in GENERATORS:
        if count is None or count < 1:
            raise BeaconLabError("placement.count", f"layout {layout!r} needs a positive count")
        if layout == "grid":
            placement = grid_layout(plan, count, channels)
        elif layout == "perimeter":
            placement = perimeter_layout(plan, count, channels)
        else:
            placement = random_layout(plan, count, channels, seed)
    else:
        raise BeaconLabError(
            "placement.layout", f"unknown layout {layout!r}: use nbp:<name>, {', '.join(GENERATORS)}"
        )
    _check_inside(plan, placement, "placement.beacons")
    return snap_to_sites(plan, placement) if snap else placement


def fixed_placement(spec: ExperimentSpec, plan: FloorPlan, snap: bool | None = None) -> Placement:
    """The spec's fixed placement on ``plan`` (layout or explicit beacons)."""
    p = spec.placement
    beacons = None if p.beacons is None else [b.model_dump() for b in p.beacons]
    return make_placement(
        plan, layout=p.layout, channels=spec.channels, beacons=beacons, count=p.count,
        snap=p.snap if snap is None else snap, seed=spec.seed,
    )
