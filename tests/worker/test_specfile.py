"""Spec files with the command line's --preset and --set: one-line errors naming the file,
the field, and the field meant."""

from __future__ import annotations

import json

import pytest

from worker.specfile import SpecFileError, load_spec


@pytest.fixture
def spec_file(tmp_path):
    path = tmp_path / "spec.json"
    path.write_text(json.dumps({"name": "s", "training": {"preset": "quick", "iterations": 500}}))
    return path


def test_preset_and_sets_apply_in_order_and_win_over_the_file(spec_file):
    spec = load_spec(spec_file, preset="smoke", sets=["training.iterations=120", "channels=4", "map=map2",
                                                      "placement.regularizer.eta=0.5"])
    assert spec.training.preset == "smoke" and spec.training.batch_size == 128  # --preset outranks the file's
    assert spec.training.iterations == 120 and spec.channels == 4 and spec.map == "map2"
    assert spec.placement.regularizer.eta == 0.5
    assert json.loads(spec_file.read_text())["training"]["iterations"] == 500  # the file is left alone


@pytest.mark.parametrize("sets, needle", [
    (["training.iteratons=5"], "training.iteratons: Extra inputs are not permitted (did you mean 'training.iterations'?)"),
    (["training.lr=-1"], "training.lr: Input should be greater than 0"),
    (["channels"], "--set: 'channels': expected PATH=VALUE"),
    (["name.first=x"], "--set name.first: 'name' is not a section of the spec"),
    (["placment.kind=fixed"], "(did you mean 'placement'?)"),
])
def test_bad_overrides_are_one_line_naming_the_file_and_field(spec_file, sets, needle):
    with pytest.raises(SpecFileError) as info:
        load_spec(spec_file, sets=sets)
    message = str(info.value)
    assert needle in message and "\n" not in message
    if not sets[0].startswith(("channels", "name.")):
        assert message.startswith(f"{spec_file}: ")


def test_an_unknown_preset_and_unreadable_files_are_one_line(tmp_path, spec_file):
    with pytest.raises(SpecFileError, match="--preset 'fast': one of smoke, quick, paper"):
        load_spec(spec_file, preset="fast")
    bad = tmp_path / "bad.yaml"
    bad.write_text("training: [unclosed\n  iterations: 3\n")
    with pytest.raises(SpecFileError) as info:
        load_spec(bad)
    assert str(info.value).startswith(f"{bad}: not valid YAML") and "\n" not in str(info.value)
    with pytest.raises(SpecFileError, match="no such spec file"):
        load_spec(tmp_path / "missing.json")


def test_a_yaml_date_is_a_field_error_not_a_crash(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text("name: 2024-01-01\npreset: smoke\n")
    with pytest.raises(SpecFileError) as info:
        load_spec(path, sets=["channels=4"])
    assert str(info.value).startswith(f"{path}: name: ") and "\n" not in str(info.value)
