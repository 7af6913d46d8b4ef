"""Spec files with the command line's --preset and --set: one-line errors naming the file,
the field, and the field meant."""

from __future__ import annotations

import json

import pytest

from worker.specfile import SpecFileError, load_spec, read_spec_file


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


@pytest.mark.parametrize(
    "sets, needle",
    [
        (
            ["training.iteratons=5"],
            "training.iteratons: Extra inputs are not permitted (did you mean 'training.iterations'?)",
        ),
        (["training.lr=-1"], "training.lr: Input should be greater than 0"),
        (["channels"], "--set: 'channels': expected PATH=VALUE"),
        (["name.first=x"], "--set name.first: 'name' is not a section of the spec"),
        (["placment.kind=fixed"], "(did you mean 'placement'?)"),
        (["iterations=200"], "iterations: Extra inputs are not permitted (did you mean 'training.iterations'?)"),
    ],
)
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


def test_a_request_body_and_a_sweep_section_read_alike_with_paths_from_the_files_folder(tmp_path, monkeypatch):
    (tmp_path / "plans").mkdir()
    (tmp_path / "plans" / "office.txt").write_text("1000 700\n5 5\n")
    inline = tmp_path / "inline.json"
    inline.write_text(json.dumps({"map": "plans/office.txt", "sweep": {"seed": [0, 1]}}))
    body = tmp_path / "body.json"
    body.write_text(json.dumps({"spec": {"map": "plans/office.txt"}, "sweep": {"seed": [0, 1]}}))
    monkeypatch.chdir(tmp_path / "plans")  # anywhere but the spec's folder
    for path in (inline, body):
        data, sweep = read_spec_file(path)
        assert sweep == {"seed": [0, 1]} and "sweep" not in data
        assert data["map"] == str((tmp_path / "plans" / "office.txt").resolve())
    (tmp_path / "builtin.json").write_text(json.dumps({"map": "map2"}))
    assert read_spec_file(tmp_path / "builtin.json") == ({"map": "map2"}, None)


def test_a_missing_map_file_or_survey_folder_is_named_as_missing(tmp_path):
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"map": "plans/gone.json"}))
    with pytest.raises(SpecFileError, match=r"map: no such map file .*plans/gone\.json"):
        read_spec_file(spec)
    spec.write_text(json.dumps({"kind": "survey", "survey": {"dataset": "data/none"}}))
    with pytest.raises(SpecFileError, match=r"survey\.dataset: no such survey folder"):
        read_spec_file(spec)
    spec.write_text(json.dumps({"kind": "survey", "survey": {"dataset": "stored-name"}}))  # a stored dataset's name
    assert read_spec_file(spec)[0]["survey"]["dataset"] == "stored-name"
