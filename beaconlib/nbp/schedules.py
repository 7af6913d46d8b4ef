"""Annealing schedules, all expressed as fractions of the run so they scale to any length.

The ``paper`` values reproduce the authors' code: alpha_t = 1 + 125 (t/T)^2, hard argmax
from 0.9 T on, lambda_t = 0.2 * eta^(t / 0.1 T),
and a constant learning rate."""

from __future__ import annotations

import math
from dataclasses import dataclass

from beaconlib.specs import ExperimentSpec


@dataclass(frozen=True)
class Schedule:
    """alpha, the hard switch, lambda and the learning-rate factor at iteration t of a run of
    ``iterations``; built from a spec by ``from_spec`` (the values live in the spec and its
    presets, nowhere else)."""

    iterations: int
    alpha_max: float  # alpha at t = T
    alpha_power: float
    hard_fraction: float
    lambda0: float
    eta: float
    decay_fraction: float
    lambda_floor: float
    lambda_steps: bool  # eta applied in steps every decay_fraction T (the reference code)
    lr_decay_start: float | None  # None: constant learning rate (the paper)

    @classmethod
    def from_spec(cls, spec: ExperimentSpec) -> Schedule:
        t, reg = spec.training, spec.placement.regularizer
        return cls(iterations=t.iterations, alpha_max=t.alpha_max, alpha_power=t.alpha_power,
                   hard_fraction=t.hard_fraction, lambda0=reg.lambda0, eta=reg.eta,
                   decay_fraction=reg.decay_fraction, lambda_floor=reg.floor, lr_decay_start=t.lr_decay_start,
                   lambda_steps=reg.decay == "steps")

    def progress(self, t: int) -> float:
        return min(max(t / max(self.iterations, 1), 0.0), 1.0)

    def alpha(self, t: int) -> float:
        return 1.0 + (self.alpha_max - 1.0) * self.progress(t) ** self.alpha_power

    def hard(self, t: int) -> bool:
        return t >= self.hard_fraction * self.iterations

    def lam(self, t: int) -> float:
        decay_steps = max(self.decay_fraction * self.iterations, 1e-12)
        exponent = math.floor(t / decay_steps) if self.lambda_steps else t / decay_steps
        return max(self.lambda0 * self.eta**exponent, self.lambda_floor)

    def lr_factor(self, t: int) -> float:
        """Localizer learning-rate multiplier: 1, then a cosine to 0 from ``lr_decay_start`` T."""
        if self.lr_decay_start is None:
            return 1.0
        start = self.lr_decay_start
        u = (self.progress(t) - start) / max(1.0 - start, 1e-12)
        return 1.0 if u <= 0 else 0.5 * (1.0 + math.cos(math.pi * min(u, 1.0)))
