"""The one preset table: a spec that names a preset gets exactly the table's values in
every section, and anything it sets itself wins."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from beaconlib.presets import DEFAULT_PRESET, PRESETS, is_preset, preset_values, resolve
from beaconlib.specs import ExperimentSpec, parse_spec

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


def test_the_paper_preset_is_the_reference_code():
    """Each value as the seed-000 authors' code has it (their notes, docs/implementation-notes.md)."""
    spec = parse_spec({"preset": "paper"})
    t, inf, e, reg = spec.training, spec.inference, spec.evaluation, spec.placement.regularizer
    # Training: 1,000,000 iterations, batches of 1000 from a fixed set of uniform locations
    # (gen_train_data.py's default 100,000), phases fresh every batch; SGD lr 0.01, momentum
    # 0.9; gradients clipped element-wise to [-1, 1]; a phase per beacon and channel
    assert (t.iterations, t.batch_size, t.locations, t.location_count) == (1_000_000, 1000, "uniform", 100_000)
    assert (t.lr, t.momentum, t.clip, t.placement_optimizer, t.placement_lr) == (0.01, 0.9, 1.0, "sgd", 0.01)
    assert (t.phases, t.phase_draws, t.lr_decay_start, t.bn_recalibration) == ("per-channel", "continuous", None, 0)
    # alpha_t = 1 + (sqrt(125)/1e6 t)^2, hard argmax after 900,000
    assert (t.alpha_max, t.alpha_power, t.hard_fraction) == (126.0, 2.0, 0.9)
    # lambda_t = 0.2 eta^floor(t / 100,000), eta 0.25 on map 1 and 0.5 on map 2
    assert (reg.lambda0, reg.decay, reg.decay_fraction, reg.eta) == (0.2, "steps", 0.1, 0.25)
    assert parse_spec({"preset": "paper", "map": "map2"}).placement.regularizer.eta == 0.5
    assert parse_spec({"preset": "paper", "map": "map2",
                       "placement": {"regularizer": {"eta": 0.3}}}).placement.regularizer.eta == 0.3
    assert parse_spec({"map": "map2"}).placement.regularizer.eta == 0.25  # quick keeps its own
    # 6 blocks of [FC 1024 -> BN -> ReLU] x 2 + max-out of 4; no bias before BN, sqrt(2) b after
    assert (inf.width, inf.blocks, inf.input_transform, inf.layers) == (1024, 6, "none", "reference")
    # evaluation: 0.001, 0.005, ... (step 0.004), 100 draws in blocks of 20, continuous phases
    assert (e.step, e.offset, e.draws, e.block, e.phase_draws) == (0.004, 0.001, 100, 20, "continuous")


def test_a_hostile_map_value_is_a_validation_error_not_a_crash():
    with pytest.raises(ValidationError) as info:
        parse_spec({"preset": "paper", "map": ["map2"]})
    assert info.value.errors()[0]["loc"] == ("map",)


def test_resolve_is_the_one_merge_of_a_spec_with_the_table():
    """presets.resolve: the top-level preset is the sections' unless they name their own,
    explicit values win (an explicit null too, but not in inference), inference and the
    regulariser follow the training preset, the paper's eta per built-in map; what a
    validator must refuse is left as it is."""
    data = {"preset": "smoke", "map": "map2", "training": {"preset": "paper", "lr": 0.5, "lr_decay_start": None},
            "inference": {"width": None}, "placement": {"kind": "learned", "regularizer": {}}}
    out = resolve(data)
    assert out["training"] == {**preset_values("paper", "training"), "lr": 0.5, "lr_decay_start": None,
                               "preset": "paper"}
    assert out["evaluation"] == {**preset_values("smoke", "evaluation"), "preset": "smoke"}
    assert out["inference"] == preset_values("paper", "inference")  # the null width is the preset's
    assert out["placement"]["regularizer"] == {**preset_values("paper", "regularizer"), "eta": 0.5}
    assert data["training"] == {"preset": "paper", "lr": 0.5, "lr_decay_start": None}  # not changed in place
    assert resolve({})["training"] == {**preset_values(DEFAULT_PRESET, "training"), "preset": DEFAULT_PRESET}
    assert ExperimentSpec.model_validate(resolve(data)) == parse_spec(data)  # what the spec's validator runs
    for refused in ({"training": {"preset": "fast"}}, {"training": [1]}):
        assert resolve(refused)["training"] == refused["training"]
    assert resolve([1]) == [1]
