from __future__ import annotations

import pytest

from beaconlib.nbp.schedules import Schedule
from beaconlib.specs import parse_spec


def schedule(iterations: int, preset: str = "paper", decay: str | None = None, **training) -> Schedule:
    regularizer = {"eta": 0.25, **({"decay": decay} if decay else {})}
    return Schedule.from_spec(parse_spec({"training": {"preset": preset, "iterations": iterations, **training},
                                          "placement": {"regularizer": regularizer}}))


def test_paper_schedule_values():
    s = schedule(1_000_000)
    assert s.alpha(0) == 1.0
    assert s.alpha(1_000_000) == pytest.approx(126.0)
    assert s.alpha(500_000) == pytest.approx(1 + (125**0.5 / 1e6 * 500_000) ** 2)
    assert not s.hard(899_999) and s.hard(900_000)
    # the reference code's staircase: lambda_t = 0.2 eta^floor(t / 100,000) (NOTES.md)
    assert s.lam(0) == s.lam(99_999) == pytest.approx(0.2)
    assert s.lam(100_000) == pytest.approx(0.05)
    assert s.lam(250_000) == pytest.approx(0.2 * 0.25**2)


def test_a_smooth_decay_meets_the_staircase_at_its_steps_and_lies_below_between():
    smooth, steps = schedule(1_000_000, decay="smooth"), schedule(1_000_000)
    assert smooth.lam(250_000) == pytest.approx(0.2 * 0.25**2.5)
    for t in (0, 100_000, 500_000):
        assert smooth.lam(t) == pytest.approx(steps.lam(t))
    assert all(smooth.lam(t) < steps.lam(t) for t in (50_000, 150_000, 999_999))


def test_schedules_scale_with_the_run_length():
    long, short = schedule(1_000_000), schedule(1000)
    for frac in (0.0, 0.3, 0.89, 0.95):
        assert long.alpha(int(frac * 1e6)) == pytest.approx(short.alpha(int(frac * 1000)))
        assert long.hard(int(frac * 1e6)) == short.hard(int(frac * 1000))
        assert long.lam(int(frac * 1e6)) == pytest.approx(short.lam(int(frac * 1000)))


def test_learning_rate_is_constant_unless_a_cosine_tail_is_asked_for():
    assert {schedule(1000).lr_factor(t) for t in (0, 500, 999, 1000)} == {1.0}
    s = schedule(1000, lr_decay_start=0.8)
    assert s.lr_factor(0) == s.lr_factor(800) == 1.0
    assert s.lr_factor(900) == pytest.approx(0.5)
    assert s.lr_factor(1000) == pytest.approx(0.0, abs=1e-12)
    tail = [s.lr_factor(t) for t in range(800, 1001, 10)]
    assert all(a > b for a, b in zip(tail, tail[1:], strict=False))
