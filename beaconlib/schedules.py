"""Annealing schedules, all expressed as fractions of the run so they scale to any length.

The ``paper`` values reproduce the authors' code: alpha_t = 1 + 125 (t/T)^2, hard argmax
from 0.9 T on, lambda_t = 0.2 * eta^(t / 0.1 T),
and a constant learning rate."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Schedule:
    iterations: int
    alpha_max: float = 126.0  # alpha at t = T
    alpha_power: float = 2.0
    hard_fraction: float = 0.9
    lambda0: float = 0.2
    eta: float = 0.25
    decay_fraction: float = 0.1
    lambda_floor: float = 0.0
    lr_decay_start: float | None = None  # None: constant learning rate (the paper)

    def progress(self, t: int) -> float:
        return min(max(t / max(self.iterations, 1), 0.0), 1.0)

    def alpha(self, t: int) -> float:
        return 1.0 + (self.alpha_max - 1.0) * self.progress(t) ** self.alpha_power

    def hard(self, t: int) -> bool:
        return t >= self.hard_fraction * self.iterations

    def lam(self, t: int) -> float:
        decay_steps = max(self.decay_fraction * self.iterations, 1e-12)
        return max(self.lambda0 * self.eta ** (t / decay_steps), self.lambda_floor)

    def lr_factor(self, t: int) -> float:
        """Localizer learning-rate multiplier: 1, then a cosine to 0 from ``lr_decay_start`` T."""
        if self.lr_decay_start is None:
            return 1.0
        start = self.lr_decay_start
        u = (self.progress(t) - start) / max(1.0 - start, 1e-12)
        return 1.0 if u <= 0 else 0.5 * (1.0 + math.cos(math.pi * min(u, 1.0)))
