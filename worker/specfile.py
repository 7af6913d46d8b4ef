"""Read a spec file (JSON or YAML) into a validated ExperimentSpec, with readable errors."""

from __future__ import annotations

import json
from pathlib import Path

import yaml
from pydantic import ValidationError

from beaconlib import ExperimentSpec, format_validation_error, parse_spec


class SpecFileError(Exception):
    pass


def read_spec_data(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise SpecFileError(f"cannot read spec file {str(path)!r}: no such file")
    text = path.read_text()
    try:
        data = yaml.safe_load(text) if path.suffix.lower() in (".yaml", ".yml") else json.loads(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise SpecFileError(f"{path}: not valid {'YAML' if path.suffix.lower() in ('.yaml', '.yml') else 'JSON'}: {exc}") from None
    if not isinstance(data, dict):
        raise SpecFileError(f"{path}: a spec must be a mapping of fields")
    return data


def load_spec(path: str | Path) -> ExperimentSpec:
    data = read_spec_data(path)
    try:
        return parse_spec(data)
    except ValidationError as exc:
        raise SpecFileError(f"{path}: invalid spec\n{format_validation_error(exc)}") from None
