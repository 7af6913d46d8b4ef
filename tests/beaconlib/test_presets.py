"""The one preset table: a spec that names a preset gets exactly the table's values in
every section, and anything it sets itself wins."""

from __future__ import annotations

import pytest

from beaconlib.presets import PRESETS, is_preset, preset_values
from beaconlib.specs import parse_spec

SECTIONS = {"training": lambda s: s.training, "inference": lambda s: s.inference,
            "evaluation": lambda s: s.evaluation, "regularizer": lambda s: s.placement.regularizer}


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("section", sorted(SECTIONS))
def test_a_named_preset_fills_every_section_from_the_table(name, section):
    spec = parse_spec({"preset": name})
    values = SECTIONS[section](spec).model_dump()
    assert {k: values[k] for k in PRESETS[name][section]} == PRESETS[name][section]


def test_every_preset_has_the_same_sections_and_fields():
    shapes = {name: {section: set(values) for section, values in table.items()} for name, table in PRESETS.items()}
    first = next(iter(shapes.values()))
    assert set(first) == set(SECTIONS)
    for name, shape in shapes.items():
        # a field one preset sets and another leaves to the spec's default is a silent difference;
        # only lr_decay_start and compile are left to their field defaults (None, False) on purpose
        assert {s: f - {"lr_decay_start", "compile"} for s, f in shape.items()} == \
               {s: f - {"lr_decay_start", "compile"} for s, f in first.items()}, name


def test_sections_choose_their_own_preset_and_the_top_level_is_the_default():
    spec = parse_spec({"preset": "smoke", "evaluation": {"preset": "paper"}})
    assert spec.training.iterations == PRESETS["smoke"]["training"]["iterations"]
    assert spec.evaluation.step == PRESETS["paper"]["evaluation"]["step"]
    # the localizer and the regulariser follow the training preset
    spec = parse_spec({"preset": "quick", "training": {"preset": "paper"}})
    assert spec.inference.width == PRESETS["paper"]["inference"]["width"]
    assert spec.placement.regularizer.decay_fraction == PRESETS["paper"]["regularizer"]["decay_fraction"]
    assert spec.evaluation.draws == PRESETS["quick"]["evaluation"]["draws"]


def test_explicit_values_win_an_explicit_null_included():
    spec = parse_spec({"training": {"iterations": 7, "lr_decay_start": None}, "inference": {"width": 32},
                       "placement": {"regularizer": {"decay_fraction": 0.3}}})
    assert spec.training.iterations == 7 and spec.training.lr_decay_start is None
    assert spec.inference.width == 32 and spec.placement.regularizer.decay_fraction == 0.3
    # a null localizer width is the preset's (the field is optional only to let presets fill it)
    assert parse_spec({"inference": {"width": None}}).inference.width == PRESETS["quick"]["inference"]["width"]


def test_preset_values_are_copies_and_names_are_checked():
    values = preset_values("quick", "training")
    values["iterations"] = 1
    assert PRESETS["quick"]["training"]["iterations"] != 1
    assert is_preset("paper") and not is_preset("fast") and not is_preset(["quick"])
