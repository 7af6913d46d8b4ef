"""Spec parsing: hostile shapes are validation errors with their path, never a TypeError."""

import pytest
from pydantic import ValidationError

from beaconlib.specs import parse_spec


@pytest.mark.parametrize("spec,loc", [
    ({"preset": ["smoke"]}, ("preset",)),  # found by the stateful fuzzer: was a 500
    ({"preset": {"a": 1}}, ("preset",)),
    ({"training": {"preset": ["quick"]}}, ("training", "preset")),
    ({"evaluation": {"preset": [1]}}, ("evaluation", "preset")),
    ({"training": ["x"]}, ("training",)),
])
def test_an_unhashable_preset_is_a_validation_error_naming_it(spec, loc):
    with pytest.raises(ValidationError) as info:
        parse_spec(spec)
    assert any(tuple(err["loc"][: len(loc)]) == loc for err in info.value.errors()), info.value.errors()


def test_a_section_preset_fills_what_the_user_left_out():
    spec = parse_spec({"preset": "smoke", "training": {"iterations": 7}})
    assert spec.training.preset == "smoke" and spec.training.iterations == 7
    assert spec.training.batch_size == 128 and spec.evaluation.preset == "smoke"
