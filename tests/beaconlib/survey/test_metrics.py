"""Survey metrics: per-point errors and the competition statistics."""

from __future__ import annotations

import numpy as np
import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.survey.metrics import point_errors, summary


def test_errors_and_statistics_of_known_values():
    truth = np.zeros((4, 2))
    estimated = np.array([[3.0, 4.0], [0.0, 1.0], [0.0, 2.0], [0.0, 3.0]])
    errors = point_errors(estimated, truth)
    assert errors.tolist() == [5.0, 1.0, 2.0, 3.0]
    s = summary(errors)
    assert s["mean"] == 2.75 and s["median"] == 2.5 and s["rmse"] == pytest.approx(np.sqrt(39 / 4))
    assert s["p75"] == pytest.approx(3.5) and s["p95"] == pytest.approx(4.7)
    assert "floor_hit_rate" not in s


def test_floor_hit_rate_where_floors_exist():
    s = summary(np.ones(4), floor_estimated=np.array([0, 1, 1, 2]), floor_truth=np.array([0, 1, 2, 2]))
    assert s["floor_hit_rate"] == 0.75


def test_bad_estimates_are_refused():
    with pytest.raises(BeaconLabError):
        point_errors(np.array([[np.nan, 0.0]]), np.zeros((1, 2)))
    with pytest.raises(BeaconLabError):
        point_errors(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(BeaconLabError):
        summary(np.array([]))
