"""What the pages share (service.pages.common), without a database: a swept value as a table
cell, the mean and sample standard deviation, a sweep's summary per swept value (the seed
left out, the RMSE averaged over the runs that have one) and the templates' ``num`` filter."""

from __future__ import annotations

import math
import statistics

import pytest

from service.pages.common import TEMPLATES, _fmt, cell, mean_std, sweep_summary


@pytest.mark.parametrize("value, shown", [
    ("map1", "map1"),
    ("", ""),
    (3, "3"),
    (0.1, "0.1"),
    (2.50, "2.5"),
    (1e-7, "1e-07"),
    (1234567.0, "1.23457e+06"),  # %g: six significant digits
    (True, "True"),  # a bool is no number
    (None, "None"),
    ([1, 2], "[1, 2]"),
])
def test_a_cell_shows_a_string_as_it_is_and_a_number_in_its_shortest_form(value, shown):
    assert cell(value) == shown


def test_mean_std_is_the_mean_and_the_sample_standard_deviation():
    values = [1.0, 2.0, 4.0, 7.0]
    mean, std = mean_std(values)
    assert mean == pytest.approx(3.5)
    assert std == pytest.approx(statistics.stdev(values))  # n - 1: the sample's
    assert std != pytest.approx(statistics.pstdev(values))
    assert mean_std([2.0, 2.0]) == (2.0, 0.0)


def test_mean_std_has_no_deviation_below_two_values():
    assert mean_std([]) == (None, None)
    assert mean_std([0.25]) == (0.25, None)


def test_a_sweep_summary_is_per_swept_value_without_the_seed():
    points = [
        ({"seed": 0, "training.lr": 0.1, "map": "map1"}, 1.0),
        ({"seed": 1, "training.lr": 0.1, "map": "map2"}, 3.0),
        ({"seed": 0, "training.lr": 0.01, "map": "map1"}, None),  # not measured (yet)
        ({"seed": 1, "training.lr": 0.01, "map": "map2"}, 2.0),
    ]
    rows = sweep_summary(points, ["seed", "training.lr", "map"])
    assert [(r["key"], r["value"], r["runs"], r["measured"]) for r in rows] == [
        ("training.lr", "0.1", 2, 2), ("training.lr", "0.01", 2, 1), ("map", "map1", 2, 1), ("map", "map2", 2, 2)]
    by = {(r["key"], r["value"]): r for r in rows}
    assert by["training.lr", "0.1"]["mean"] == pytest.approx(2.0)
    assert by["training.lr", "0.1"]["std"] == pytest.approx(math.sqrt(2))
    assert (by["training.lr", "0.01"]["mean"], by["training.lr", "0.01"]["std"]) == (2.0, None)
    assert (by["map", "map1"]["mean"], by["map", "map1"]["std"]) == (1.0, None)
    assert by["map", "map2"]["mean"] == pytest.approx(2.5)


def test_a_sweep_summary_of_the_seed_alone_or_of_no_measured_run():
    points = [({"seed": 0, "channels": 2}, None), ({"seed": 1, "channels": 2}, None)]
    assert sweep_summary(points, ["seed"]) == []
    assert sweep_summary(points, ["channels"]) == [
        {"key": "channels", "value": "2", "runs": 2, "measured": 0, "mean": None, "std": None}]
    assert sweep_summary([], ["channels"]) == []


def test_a_sweep_summary_groups_equal_numbers_as_one_cell():
    points = [({"channels": 2}, 1.0), ({"channels": 2.0}, 3.0), ({}, 5.0)]  # a point without the key: "None"
    rows = sweep_summary(points, ["channels"])
    assert [(r["value"], r["runs"], r["mean"]) for r in rows] == [("2", 2, 2.0), ("None", 1, 5.0)]


@pytest.mark.parametrize("value, shown", [
    (None, "–"),
    (float("inf"), "inf"),
    (float("-inf"), "-inf"),
    (float("nan"), "nan"),
    (0.123456789, "0.1235"),
    (12345.678, "1.235e+04"),
    (2.0, "2"),
    (5, "5"),  # an int as it is, never rounded
    (123456789, "123456789"),
    ("text", "text"),
])
def test_the_num_filter(value, shown):
    assert _fmt(value) == shown
    assert TEMPLATES.env.from_string("{{ v|num }}").render(v=value) == shown


def test_the_num_filter_takes_its_digits():
    assert _fmt(0.123456789, 2) == "0.12"
    assert TEMPLATES.env.from_string("{{ v|num(6) }}").render(v=0.123456789) == "0.123457"
