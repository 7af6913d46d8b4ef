"""RF propagation of seed 000 (Eq. 3-4) with the constants of the authors' code.

``P_l(v) = P0 * max(d, dmin)^-zeta * beta^walls``, and in a building of several floors
``* 10^(-floor_db * floors / 10)``: Seidel & Rappaport's (1992) floor attenuation factor,
``floor_db`` dB for each floor between the receiver's and the beacon's (0 in every preset,
and no floors unless the receivers and beacons carry them: the maps are one floor, so every
single-floor figure is the same as without the term); ``d`` is 3-D where they carry heights
(``vertical``: the height between receiver and beacon). Per channel the receiver measures
``(n1 + sum_l I_l^c sqrt(P_l) cos phi) ^ 2 + (n2 + sum_l I_l^c sqrt(P_l) sin phi) ^ 2``,
saturated at ``saturation``. ``I`` is a one-hot assignment (hard) or the softmax
probabilities (soft, for training): one code path serves both, so a one-hot soft
assignment gives exactly the hard powers for the same random draws. The phases phi are
drawn per beacon (shared by the channels a soft assignment spreads it over) or per beacon
and channel (the reference code's soft model); see ``RFModel.powers``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch

from beaconlib import interrupt
from beaconlib.errors import BeaconLabError
from beaconlib.sim.geometry import as_tensor64, count_crossings, crossing_eps
from beaconlib.sim.maps import FloorPlan
from beaconlib.specs import ExperimentSpec

_CHUNK_ELEMENTS = 4_000_000
_TABLE_CHUNK_ELEMENTS = 4_000_000  # (points x sites) per chunk of an amplitude table
_MIN_TABLE_ROWS = 64  # rows per chunk at least (see RFModel.amplitude_table)
_PHASE_STEP = 2 * math.pi / 32768
PHASE_MODELS = ("per-beacon", "per-channel")
PHASE_DRAWS = ("sliced", "continuous")
_DB = math.log(10) / 10  # a power ratio of x dB is exp(x * _DB)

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
    floor_db: float = 0.0  # dB per floor crossed (not a preset constant: the presets' maps are one floor)

    @classmethod
    def from_spec(cls, spec: ExperimentSpec) -> RFModel:
        """The spec's ``propagation`` section: a preset and the constants it overrides."""
        return cls(spec.propagation.preset, **spec.propagation.overrides())

    def __init__(self, preset: str = "standard", *, floor_db: float = 0.0, **overrides: float):
        if not math.isfinite(floor_db) or floor_db < 0:
            raise BeaconLabError("propagation.floor_db", f"must be finite and >= 0, got {floor_db}")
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
        object.__setattr__(self, "floor_db", float(floor_db))
        for key, value in values.items():
            object.__setattr__(self, key, float(value))

    def params(self) -> dict[str, float]:
        """The preset's constants (a spec's ``propagation`` section); ``floor_db`` apart."""
        data = asdict(self)
        data.pop("preset")
        data.pop("floor_db")
        return data

    def with_noise(self, noise_std: float) -> RFModel:
        return replace(self, noise_std=noise_std)

    # -- amplitudes -------------------------------------------------------------------
    def amplitudes_from(self, points: torch.Tensor, sites: torch.Tensor, crossings: torch.Tensor,
                        floors: torch.Tensor | None = None, vertical: torch.Tensor | None = None) -> torch.Tensor:
        """sqrt(P_l(v)) for points (N, 2), sites (L, 2) and known crossing counts (N, L);
        ``floors``: floors crossed and ``vertical``: heights between receiver and site,
        (N, L) or (L,) for receivers that share a floor (``separations``), None: none
        (the one-floor model, computed exactly as without the terms)."""
        dist = torch.cdist(points.float(), sites.float())
        if vertical is not None:
            dist = torch.sqrt(dist.square() + torch.as_tensor(vertical, device=dist.device).float().square())
        dist = dist.clamp_min(self.dmin)
        log_power = (
            math.log(self.p0) - self.zeta * torch.log(dist) + crossings.float() * math.log(self.beta)
        )
        if floors is not None and self.floor_db:
            log_power = log_power - torch.as_tensor(floors, device=dist.device).float() * (self.floor_db * _DB)
        return torch.exp(0.5 * log_power)

    def amplitude_table(
        self, points: torch.Tensor, sites: torch.Tensor, crossings: torch.Tensor, device=None,
        floors: torch.Tensor | None = None, vertical: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``amplitudes_from`` over many points, in row chunks with ``interrupt.check()``
        between them; ``crossings`` (and (N, L) ``floors`` / ``vertical``) move to
        ``device`` chunk by chunk. The table is the
        one-piece result bit for bit: every chunk has more than 25 rows (``torch.cdist``
        takes its matrix-product path for the chunk whenever it does for the whole)."""
        def rows_of(x, start, stop):
            if x is None:
                return None
            x = torch.as_tensor(x)
            x = x[start:stop] if x.dim() == 2 else x
            return x if device is None else x.to(device)

        rows = max(_MIN_TABLE_ROWS, _TABLE_CHUNK_ELEMENTS // max(1, len(sites)))
        starts = list(range(0, len(points), rows))
        if len(starts) > 1 and len(points) - starts[-1] < _MIN_TABLE_ROWS:
            starts.pop()  # a short last chunk joins the one before
        bounds = [*starts[1:], len(points)]
        parts = []
        for start, stop in zip(starts, bounds, strict=True):
            interrupt.check()
            parts.append(self.amplitudes_from(points[start:stop], sites, rows_of(crossings, start, stop),
                                              rows_of(floors, start, stop), rows_of(vertical, start, stop)))
        if not parts:
            return self.amplitudes_from(points, sites, rows_of(crossings, 0, None), rows_of(floors, 0, None),
                                        rows_of(vertical, 0, None))
        return torch.cat(parts)

    def amplitudes(self, plan: FloorPlan, points: torch.Tensor, sites: torch.Tensor | None = None, *,
                   floor=None, site_floor=None, height=None, site_height=None) -> torch.Tensor:
        """(N, L) amplitudes at ``points`` for every candidate site (or the given ``sites``);
        ``floor`` (N,) / ``site_floor`` (L,): the receivers' and sites' floors (both, or
        no floors), ``height`` / ``site_height`` likewise their heights."""
        points = as_tensor64(points)
        site_t = as_tensor64(plan.sites if sites is None else sites)
        crossings = count_crossings(points, site_t, plan.walls, crossing_eps(plan))
        return self.amplitudes_from(points, site_t, crossings, separations(floor, site_floor),
                                    separations(height, site_height))

    # -- powers -----------------------------------------------------------------------
    def powers(
        self,
        amplitudes: torch.Tensor,
        assignment: torch.Tensor,
        generator: torch.Generator | None = None,
        phases: str = "per-beacon",
        draws: str = "sliced",
    ) -> torch.Tensor:
        """Channel powers (N, C) for amplitudes (N, L) and an (L, C) assignment.

        ``phases="per-beacon"``: one phase per (sample, beacon), shared by the channels a
        soft assignment spreads the beacon over; the field is then two (N, L) @ (L, C)
        matmuls. With a one-hot assignment this is the hard model exactly.
        ``phases="per-channel"``: an independent phase per (sample, beacon, channel), as the
        reference code draws them in the soft case (the ``paper`` preset); one-hot
        assignments give the same distribution, at C times the random draws.
        ``draws="sliced"``: phases on 32,768 angles, four from each random word
        (``uniform_phases``); ``"continuous"``: one float draw each, as the reference code.
        Noise is drawn per (sample, channel); everything from ``generator``."""
        if phases not in PHASE_MODELS:
            raise ValueError(f"unknown phase model {phases!r}; one of {PHASE_MODELS}")
        if draws not in PHASE_DRAWS:
            raise ValueError(f"unknown phase draws {draws!r}; one of {PHASE_DRAWS}")
        draw = uniform_phases if draws == "sliced" else continuous_phases
        n, num_sites = amplitudes.shape
        per_sample = num_sites * (assignment.shape[1] if phases == "per-channel" else 2)
        # temporaries are chunked over samples so memory stays flat whatever the batch
        # (a 544-beacon evaluation batch would otherwise need GBs); a multiple of 4 samples,
        # so chunks consume whole random words and draw exactly what one piece would
        step = max(4, _CHUNK_ELEMENTS // max(1, per_sample) // 4 * 4)
        field = self._field_per_channel if phases == "per-channel" else self._field_per_beacon
        if step >= n:
            return self._detect(*field(amplitudes, assignment, generator, draw), generator)
        parts = []
        for i in range(0, n, step):
            interrupt.check()
            parts.append(field(amplitudes[i : i + step], assignment, generator, draw))
        in_phase = torch.cat([p[0] for p in parts])
        quadrature = torch.cat([p[1] for p in parts])
        return self._detect(in_phase, quadrature, generator)

    def _detect(self, in_phase, quadrature, generator):
        noise = torch.randn((2, *in_phase.shape), generator=generator, device=in_phase.device) * self.noise_std
        return ((in_phase + noise[0]).square() + (quadrature + noise[1]).square()).clamp(max=self.saturation)

    @staticmethod
    def _field_per_beacon(amplitudes, assignment, generator, draw):
        n = len(amplitudes)
        phase = draw(amplitudes.shape, generator, amplitudes.device)
        phasors = torch.cat([torch.cos(phase).mul_(amplitudes), torch.sin(phase).mul_(amplitudes)])
        field = phasors @ assignment  # (2N, C); the gradient to the assignment is one matmul too
        return field[:n], field[n:]

    @staticmethod
    def _field_per_channel(amplitudes, assignment, generator, draw):
        # (C, N, L) layout: per channel a matrix-vector product, so neither direction
        # materialises the (N, L, C) weighted amplitudes
        n, num_sites = amplitudes.shape
        channels = assignment.shape[1]
        phase = draw((channels, n, num_sites), generator, amplitudes.device)
        weights = assignment.t().unsqueeze(-1)  # (C, L, 1)
        in_phase = torch.bmm(torch.cos(phase).mul_(amplitudes), weights).squeeze(-1).t()
        quadrature = torch.bmm(torch.sin(phase).mul_(amplitudes), weights).squeeze(-1).t()
        return in_phase, quadrature


def separations(receiver, site) -> torch.Tensor | None:
    """(N, L) |receiver - site| (floors crossed, or heights between) for the receivers' (N,)
    and the sites' (L,) values; None unless both are given."""
    if receiver is None and site is None:
        return None
    if receiver is None or site is None:
        raise ValueError("give the floors (or heights) of both the receivers and the sites, or of neither")
    r = torch.as_tensor(receiver, dtype=torch.float64).reshape(-1, 1)
    s = torch.as_tensor(site, dtype=torch.float64).reshape(1, -1)
    return (r - s).abs()


def uniform_phases(shape, generator: torch.Generator | None, device=None) -> torch.Tensor:
    """Independent uniform phases, four from each 64-bit random word.

    The phases are the bulk of the simulation's random numbers, and torch's CPU generator
    costs about as much per 64-bit word as per float, so slicing each word into four 16-bit
    integers quarters the generator calls. An int16 ``k`` maps to ``k * 2 pi / 32768``: the
    three low slices (full 16 bits) cover two turns, the top slice (15 bits: random_ leaves
    the sign bit clear) one turn, so every phase is uniform on 32,768 equally spaced angles
    (a resolution of 2e-4 rad); the mean phasor is exactly zero, as for continuous phases."""
    count = math.prod(shape)
    words = torch.empty((count + 3) // 4, dtype=torch.int64, device=device).random_(generator=generator)
    return words.view(torch.int16)[:count].view(shape).float().mul_(_PHASE_STEP)


def continuous_phases(shape, generator: torch.Generator | None, device=None) -> torch.Tensor:
    """Independent phases uniform on [0, 2 pi), one float32 draw each (the reference code's)."""
    return torch.rand(shape, generator=generator, device=device).mul_(2 * math.pi)
