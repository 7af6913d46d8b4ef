"""RF propagation of seed 000 (Eq. 3-4) with the constants of the authors' code.

``P_l(v) = P0 * max(d, dmin)^-zeta * beta^walls``; per channel the receiver measures
``(n1 + sum_l I_l^c sqrt(P_l) cos phi) ^ 2 + (n2 + sum_l I_l^c sqrt(P_l) sin phi) ^ 2``,
saturated at ``saturation``. ``I`` is a one-hot assignment (hard) or the softmax
probabilities (soft, for training): one code path serves both, so a one-hot soft
assignment gives exactly the hard powers for the same random draws.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch

from beaconlib.errors import BeaconLabError
from beaconlib.geometry import as_tensor64, count_crossings
from beaconlib.maps import FloorPlan

_CHUNK_ELEMENTS = 4_000_000

PRESETS: dict[str, dict[str, float]] = {
    "standard": dict(p0=6.25e-4, zeta=2.0, beta=math.exp(-1.0), noise_std=0.01, saturation=1.0, dmin=0.001),
    "thin-walls": dict(p0=6.25e-4, zeta=2.0, beta=math.exp(-0.2), noise_std=0.01, saturation=1.0, dmin=0.001),
    "high-noise": dict(p0=6.25e-4, zeta=2.0, beta=math.exp(-1.0), noise_std=0.05, saturation=1.0, dmin=0.001),
}


@dataclass(frozen=True)
class RFModel:
    """The environment mapping. ``RFModel("standard", noise_std=0.02)`` overrides one constant."""

    p0: float
    zeta: float
    beta: float
    noise_std: float
    saturation: float
    dmin: float
    preset: str = "standard"

    def __init__(self, preset: str = "standard", **overrides: float):
        if preset not in PRESETS:
            raise BeaconLabError("propagation.preset", f"unknown preset {preset!r}; one of {sorted(PRESETS)}")
        unknown = set(overrides) - set(PRESETS[preset])
        if unknown:
            raise BeaconLabError(f"propagation.{sorted(unknown)[0]}", "unknown propagation parameter")
        values = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
        for key, value in values.items():
            if not math.isfinite(value):
                raise BeaconLabError(f"propagation.{key}", "must be finite")
            if key != "zeta" and value < 0 or key in ("p0", "beta", "saturation", "dmin") and value <= 0:
                raise BeaconLabError(f"propagation.{key}", f"must be positive, got {value}")
        object.__setattr__(self, "preset", preset)
        for key, value in values.items():
            object.__setattr__(self, key, float(value))

    def params(self) -> dict[str, float]:
        data = asdict(self)
        data.pop("preset")
        return data

    def with_noise(self, noise_std: float) -> RFModel:
        return replace(self, noise_std=noise_std)

    # -- amplitudes -------------------------------------------------------------------
    def amplitudes_from(self, points: torch.Tensor, sites: torch.Tensor, crossings: torch.Tensor) -> torch.Tensor:
        """sqrt(P_l(v)) for points (N, 2), sites (L, 2) and known crossing counts (N, L)."""
        dist = torch.cdist(points.float(), sites.float()).clamp_min(self.dmin)
        log_power = (
            math.log(self.p0) - self.zeta * torch.log(dist) + crossings.float() * math.log(self.beta)
        )
        return torch.exp(0.5 * log_power)

    def amplitudes(self, plan: FloorPlan, points: torch.Tensor, sites: torch.Tensor | None = None) -> torch.Tensor:
        """(N, L) amplitudes at ``points`` for every candidate site (or the given ``sites``)."""
        points = as_tensor64(points)
        site_t = as_tensor64(plan.sites if sites is None else sites)
        crossings = count_crossings(points, site_t, plan.walls)
        return self.amplitudes_from(points, site_t, crossings)

    # -- powers -----------------------------------------------------------------------
    def powers(
        self, amplitudes: torch.Tensor, assignment: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Channel powers (N, C) for amplitudes (N, L) and an (L, C) assignment.

        Phases are drawn per (sample, beacon, channel) and noise per (sample, channel), from
        ``generator``; with a one-hot assignment only each beacon's own channel phase matters,
        which is the hard model exactly."""
        n, num_sites = amplitudes.shape
        channels = assignment.shape[1]
        # (sample, site, channel) temporaries are chunked over samples so memory stays flat
        # whatever the batch (a 544-beacon evaluation batch would otherwise need GBs)
        step = max(1, _CHUNK_ELEMENTS // max(1, num_sites * channels))
        if step >= n:
            return self._powers(amplitudes, assignment, generator)
        return torch.cat([self._powers(amplitudes[i : i + step], assignment, generator) for i in range(0, n, step)])

    def _powers(self, amplitudes, assignment, generator):
        n, num_sites = amplitudes.shape
        channels = assignment.shape[1]
        device = amplitudes.device
        phase = torch.rand((n, num_sites, channels), generator=generator, device=device) * (2 * math.pi)
        noise = torch.randn((2, n, channels), generator=generator, device=device) * self.noise_std
        weighted = amplitudes.unsqueeze(-1) * assignment.unsqueeze(0)  # (N, L, C)
        in_phase = (weighted * torch.cos(phase)).sum(1) + noise[0]
        quadrature = (weighted * torch.sin(phase)).sum(1) + noise[1]
        return (in_phase.square() + quadrature.square()).clamp(max=self.saturation)
