"""A refusal's place is data: ``BeaconLabError.loc``, with ``field`` its dotted view."""

from __future__ import annotations

import pytest

from beaconlib import BeaconLabError, LimitExceeded, check_runnable, parse_spec


@pytest.mark.parametrize("field,loc", [
    ("placement.count", ("placement", "count")),
    ("map", ("map",)),
    ("walls.3", ("walls", "3")),
    ("svg path 3.d", ("svg path 3", "d")),
    ("", ()),
])
def test_a_dotted_field_is_split_into_its_loc_and_given_back(field, loc):
    exc = BeaconLabError(field, "is wrong")
    assert exc.loc == loc and exc.field == field and exc.message == "is wrong"
    assert str(exc) == (f"{field}: is wrong" if field else "is wrong")


def test_a_loc_may_be_given_as_parts_and_keeps_them():
    exc = BeaconLabError(("walls", 3, "x1"), "off the map")
    assert exc.loc == ("walls", 3, "x1") and exc.field == "walls.3.x1" and str(exc) == "walls.3.x1: off the map"
    again = BeaconLabError(exc.field, exc.message)
    assert again.field == exc.field and str(again) == str(exc)


def test_a_limit_keeps_its_loc_and_its_bound():
    exc = LimitExceeded(("body", "walls"), "walls", "too many walls")
    assert exc.loc == ("body", "walls") and exc.limit == "walls" and exc.message == "too many walls (limit walls)"
    assert isinstance(exc, BeaconLabError) and isinstance(exc, ValueError)


def test_a_library_refusal_carries_the_spec_path():
    spec = parse_spec({"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:nope"}})
    with pytest.raises(BeaconLabError) as caught:
        check_runnable(spec)
    assert caught.value.loc == ("placement", "layout")
