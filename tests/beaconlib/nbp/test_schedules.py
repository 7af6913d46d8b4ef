from __future__ import annotations

import pytest

from beaconlib.nbp.schedules import Schedule
from beaconlib.specs import parse_spec


def schedule(iterations: int, preset: str = "paper", **training) -> Schedule:
    return Schedule.from_spec(parse_spec({"training": {"preset": preset, "iterations": iterations, **training},
                                          "placement": {"regularizer": {"eta": 0.25}}}))


def test_paper_schedule_values():
    s = schedule(1_000_000)
    assert s.alpha(0) == 1.0
    assert s.alpha(1_000_000) == pytest.approx(126.0)
    assert s.alpha(500_000) == pytest.approx(1 + (125**0.5 / 1e6 * 500_000) ** 2)
    assert not s.hard(899_999) and s.hard(900_000)
    assert s.lam(0) == pytest.approx(0.2)
    assert s.lam(100_000) == pytest.approx(0.05)
    assert s.lam(250_000) == pytest.approx(0.2 * 0.25**2.5)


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
