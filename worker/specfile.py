"""Read a spec file (JSON or YAML), apply the command line's ``--preset`` and ``--set``
overrides, and validate it: every problem is one line that names the file and the field
(``specs/typo.json: training.iteratons: Extra inputs are not permitted (did you mean
'training.iterations'?)``)."""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable
from pathlib import Path

import yaml
from pydantic import ValidationError

from beaconlib import (
    BeaconLabError,
    ExperimentSpec,
    format_validation_error,
    parse_assignment,
    parse_spec,
    set_path,
)

PRESETS = ("smoke", "quick", "paper")


class SpecFileError(Exception):
    """A spec file that cannot be read or run; the message is one line naming the file."""


def read_spec_data(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise SpecFileError(f"{path}: no such spec file")
    yaml_file = path.suffix.lower() in (".yaml", ".yml")
    try:
        text = path.read_text()
        data = yaml.safe_load(text) if yaml_file else json.loads(text)
    except (json.JSONDecodeError, yaml.YAMLError, UnicodeDecodeError, OSError) as exc:
        raise SpecFileError(f"{path}: not valid {'YAML' if yaml_file else 'JSON'}: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise SpecFileError(f"{path}: a spec must be a mapping of fields")
    return data


def with_overrides(data: dict, preset: str | None = None, sets: Iterable[str] = ()) -> dict:
    """``data`` with ``--preset`` (the top-level preset) and each ``--set PATH=VALUE``
    applied, in that order; a malformed ``--set`` is a one-line error naming the option."""
    data = copy.deepcopy(data)  # the caller's dict is left alone (YAML may hold dates: no JSON round trip)
    if preset is not None:
        if preset not in PRESETS:
            raise SpecFileError(f"--preset {preset!r}: one of {', '.join(PRESETS)}")
        data["preset"] = preset
        for section in ("training", "evaluation"):  # the option outranks the file's section presets
            if isinstance(data.get(section), dict):
                data[section].pop("preset", None)
    for item in sets:
        try:
            key, value = parse_assignment(item)
            set_path(data, key, value, field=f"--set {key}")
        except BeaconLabError as exc:
            raise SpecFileError(str(exc)) from None
    return data


def validate(data: dict, path: str | Path) -> ExperimentSpec:
    try:
        return parse_spec(data)
    except ValidationError as exc:
        raise SpecFileError(f"{path}: {format_validation_error(exc)}") from None


def load_spec(path: str | Path, preset: str | None = None, sets: Iterable[str] = ()) -> ExperimentSpec:
    """The validated spec of the file at ``path`` with the command line's overrides."""
    return validate(with_overrides(read_spec_data(path), preset, sets), path)
