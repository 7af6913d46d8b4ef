"""Sweep expansion: the cartesian product of dotted spec paths, in order, on copies."""

from __future__ import annotations

import pytest

from service.sweeps import MAX_SWEEP_POINTS, SweepError, count, expand, set_path


def test_no_sweep_is_one_point_on_a_copy():
    spec = {"training": {"lr": 0.1}}
    [(point, copy)] = expand(spec, None)
    assert point == {} and copy == spec and copy is not spec and copy["training"] is not spec["training"]


def test_points_are_the_cartesian_product_in_the_order_given():
    spec = {"seed": 0, "training": {"lr": 0.1}}
    points = expand(spec, {"seed": [1, 2], "training.lr": [0.01, 0.02, 0.03]})
    assert [p for p, _ in points] == [{"seed": s, "training.lr": lr} for s in (1, 2) for lr in (0.01, 0.02, 0.03)]
    assert [(s["seed"], s["training"]["lr"]) for _, s in points] == [(p["seed"], p["training.lr"]) for p, _ in points]
    assert spec == {"seed": 0, "training": {"lr": 0.1}}  # the submitted spec is left alone
    assert count({"seed": [1, 2], "training.lr": [0.01, 0.02, 0.03]}) == 6 == len(points) and count(None) == 1


def test_a_path_may_create_a_section_but_not_descend_into_a_value():
    spec = {"map": "map1"}
    set_path(spec, "placement.regularizer.eta", 0.5)
    assert spec["placement"] == {"regularizer": {"eta": 0.5}}
    with pytest.raises(SweepError) as info:
        set_path(spec, "map.name", "x")
    assert info.value.path == "sweep.map.name"


@pytest.mark.parametrize("key", ["", "training.", ".lr", "a..b"])
def test_malformed_paths_are_refused_with_their_name(key):
    with pytest.raises(SweepError) as info:
        expand({}, {key: [1]})
    assert info.value.path == f"sweep.{key}"


def test_too_many_points_are_refused_before_any_is_made():
    side = int(MAX_SWEEP_POINTS**0.5) + 1
    with pytest.raises(SweepError) as info:
        expand({}, {"seed": list(range(side)), "channels": list(range(side))})
    assert info.value.path == "sweep" and str(side * side) in str(info.value)


def test_a_refusal_is_located_at_the_swept_key_it_comes_of():
    from service.sweeps import sweep_loc

    point = {"seed": 1, "training.lr": -1, "survey.dataset": "nope"}
    assert sweep_loc(point, ("training", "lr", 0)) == ["body", "sweep", "training", "lr"]  # the field under the key
    assert sweep_loc(point, ("survey",)) == ["body", "sweep", "survey", "dataset"]  # the key under the section
    assert sweep_loc(point, ("map",)) == ["body", "sweep", "seed"]  # the combination's: the first key
