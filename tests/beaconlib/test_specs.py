"""Spec parsing: hostile shapes are validation errors with their path, never a TypeError."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from beaconlib.specs import format_validation_error, parse_spec, spec_json_schema


def test_spec_presets_and_normalisation():
    quick = parse_spec({})
    assert quick.training.iterations == 40_000 and quick.inference.width == 256
    assert quick.training.compile and quick.training.phases == "per-beacon"
    assert quick.training.hard_fraction == 0.8 and quick.training.lr_decay_start == 0.8
    assert parse_spec({"training": {"lr_decay_start": None}}).training.lr_decay_start is None
    paper = parse_spec({"preset": "paper"})
    assert paper.training.iterations == 1_000_000 and paper.training.batch_size == 1000
    assert paper.training.placement_optimizer == "sgd" and paper.inference.width == 1024
    assert paper.training.phases == "per-channel" and not paper.training.compile
    assert paper.training.hard_fraction == 0.9 and paper.training.lr_decay_start is None
    assert paper.evaluation.draws == 100 and paper.evaluation.step == 0.004
    override = parse_spec({"preset": "paper", "training": {"iterations": 10}})
    assert override.training.iterations == 10 and override.training.batch_size == 1000
    again = parse_spec(override.model_dump(mode="json"))
    assert again == override


def test_regulariser_decay_follows_the_training_preset_unless_given():
    assert parse_spec({}).placement.regularizer.decay_fraction == 0.06
    assert parse_spec({"preset": "paper"}).placement.regularizer.decay_fraction == 0.1
    assert parse_spec({"training": {"preset": "paper"}}).placement.regularizer.decay_fraction == 0.1
    given = parse_spec({"placement": {"regularizer": {"eta": 0.5, "decay_fraction": 0.2}}})
    assert given.placement.regularizer.decay_fraction == 0.2 and given.placement.regularizer.eta == 0.5
    stored = parse_spec({"preset": "paper"}).model_dump(mode="json")
    assert parse_spec(stored).placement.regularizer.decay_fraction == 0.1


@pytest.mark.parametrize(
    "data,path",
    [
        ({"channels": 0}, "channels"),
        ({"training": {"lr": -1}}, "training.lr"),
        ({"placement": {"kind": "fixed"}}, "placement"),
        ({"inference": {"kind": "knn"}}, "spec"),
        ({"inference": {"width": 30}}, "inference"),
        ({"propagation": {"preset": "space"}}, "propagation.preset"),
        ({"surprise": 1}, "surprise"),
        ({"placement": {"kind": "fixed", "beacons": [{"x": 0.1, "y": 0.1, "channel": 9}]}}, "spec"),
    ],
)
def test_spec_errors_name_the_field(data, path):
    with pytest.raises(ValidationError) as info:
        parse_spec(data)
    assert format_validation_error(info.value).split(":")[0].startswith(path)


def test_json_schema_exports():
    schema = spec_json_schema()
    assert "kind" in schema["properties"] and "TrainingSpec" in schema["$defs"]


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


@pytest.mark.parametrize(
    "data, needs_map, total, label",
    [
        ({"preset": "smoke"}, True, 300, "learned/learned"),
        (
            {"placement": {"relaxation": "gumbel-softmax", "budget": 25}},
            True,
            40_000,
            "learned[gumbel-softmax](k=25)/learned",
        ),
        (
            {"placement": {"kind": "fixed", "layout": "nbp:beacon9"}, "inference": {"kind": "knn"}},
            True,
            0,
            "nbp:beacon9/knn",
        ),
        ({"placement": {"kind": "fixed", "layout": "grid", "count": 16}}, True, 40_000, "grid(16)/learned"),
        (
            {
                "placement": {"kind": "fixed", "beacons": [{"x": 0.1, "y": 0.1, "channel": 0}]},
                "inference": {"kind": "ranging"},
            },
            True,
            0,
            "explicit/ranging",
        ),
        ({"kind": "beacon-selection", "selection": {"trials": 50}}, False, 50, "selection:fig3"),
        ({"kind": "beacon-selection", "selection": {"study": "floorplan"}}, True, 0, "selection:floorplan"),
        ({"kind": "network-localization", "network": {"kernel": "first-tier"}}, False, 0, "network:first-tier"),
    ],
)
def test_what_a_spec_means_is_read_off_the_spec(data, needs_map, total, label):
    spec = parse_spec(data)
    assert (spec.needs_map, spec.progress_total, spec.method_label) == (needs_map, total, label)
