"""Annealing schedules, all expressed as fractions of the run so they scale to any length.

The ``paper`` values reproduce the authors' code: alpha_t = 1 + 125 (t/T)^2, hard argmax
from 0.9 T on, lambda_t = 0.2 * eta^(t / 0.1 T)."""

from __future__ import annotations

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

    def progress(self, t: int) -> float:
        return min(max(t / max(self.iterations, 1), 0.0), 1.0)

    def alpha(self, t: int) -> float:
        return 1.0 + (self.alpha_max - 1.0) * self.progress(t) ** self.alpha_power

    def hard(self, t: int) -> bool:
        return t >= self.hard_fraction * self.iterations

    def lam(self, t: int) -> float:
        decay_steps = max(self.decay_fraction * self.iterations, 1e-12)
        return max(self.lambda0 * self.eta ** (t / decay_steps), self.lambda_floor)
