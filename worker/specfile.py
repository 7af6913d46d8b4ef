"""Read a spec file (JSON or YAML), apply the command line's ``--preset`` and ``--set``
overrides, and validate it: every problem is one line that names the file and the field
(``specs/typo.json: training.iteratons: Extra inputs are not permitted (did you mean
'training.iterations'?)``).

A spec file is a spec, optionally with a ``sweep`` section, or a whole request body
``{"spec": {...}, "sweep": {...}}`` (``examples/studies/``); both read the same
(``read_spec_file``). A local file a spec names (``map``, ``survey.dataset``) is found
relative to the spec file's folder, wherever the command is typed; one that is not there is
reported as a missing file."""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable
from pathlib import Path

import yaml
from pydantic import ValidationError

from beaconlib import (
    BUILTIN_MAPS,
    PRESETS,
    BeaconLabError,
    ExperimentSpec,
    format_validation_error,
    parse_assignment,
    parse_spec,
    set_path,
)

# a map named by a file (not a built-in or stored map's name) has one of these endings or a "/"
MAP_SUFFIXES = (".txt", ".json", ".yaml", ".yml", ".svg", ".dxf", ".occ", ".png")
BODY_KEYS = {"spec", "sweep", "priority"}  # the request body form of a spec file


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
        raise SpecFileError(
            f"{path}: not valid {'YAML' if yaml_file else 'JSON'}: {' '.join(str(exc).split())}"
        ) from None
    if not isinstance(data, dict):
        raise SpecFileError(f"{path}: a spec must be a mapping of fields")
    return data


def read_spec_file(path: str | Path) -> tuple[dict, dict | None]:
    """(the spec, its sweep section or None) of the file at ``path``, in either form, with
    its local paths resolved against the file's folder (``resolve_paths``)."""
    data = read_spec_data(path)
    if isinstance(data.get("spec"), dict) and set(data) <= BODY_KEYS:
        spec, sweep = data["spec"], data.get("sweep")
    else:
        spec, sweep = data, data.pop("sweep", None)
    if sweep is not None and not isinstance(sweep, dict):
        raise SpecFileError(f"{path}: sweep: must map dotted spec paths to lists of values")
    return resolve_paths(spec, path), sweep or None


def names_a_file(value: object) -> bool:
    """``value`` (a spec's ``map``) is a file path rather than a built-in or stored map's name."""
    return isinstance(value, str) and value not in BUILTIN_MAPS and (
        "/" in value or "\\" in value or value.lower().endswith(MAP_SUFFIXES))


def resolve_paths(data: dict, spec_path: str | Path) -> dict:
    """``data`` with a relative ``map`` file and ``survey.dataset`` folder made relative to
    the spec file's folder (absolute, so they work from any directory); a map file or a
    survey folder that is not there is a one-line error naming the path looked at."""
    data = copy.deepcopy(data)
    folder = Path(spec_path).parent
    if names_a_file(data.get("map")):
        found = folder / data["map"]
        if not found.is_file():
            raise SpecFileError(f"{spec_path}: map: no such map file {_shown(found)} (paths in a spec are relative "
                                "to the spec file's folder)")
        data["map"] = str(found.resolve())
    survey = data.get("survey")
    dataset = survey.get("dataset") if isinstance(survey, dict) else None
    if isinstance(dataset, str) and ("/" in dataset or (folder / dataset).is_dir()):
        found = folder / dataset
        if not found.exists():
            raise SpecFileError(f"{spec_path}: survey.dataset: no such survey folder or file {_shown(found)} "
                                "(paths in a spec are relative to the spec file's folder)")
        survey["dataset"] = str(found.resolve())
    return data


def _shown(path: Path) -> str:
    """``path`` as typed from here: relative below the working directory, else absolute."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def with_overrides(data: dict, preset: str | None = None, sets: Iterable[str] = ()) -> dict:
    """``data`` with ``--preset`` (the top-level preset) and each ``--set PATH=VALUE``
    applied, in that order; a malformed ``--set`` is a one-line error naming the option."""
    data = copy.deepcopy(data)  # the caller's dict is left alone (YAML may hold dates: no JSON round trip)
    if preset is not None:
        if preset not in PRESETS:
            raise SpecFileError(f"--preset {preset!r}: one of {', '.join(PRESETS)}")  # beaconlib's one table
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
    data, _sweep = read_spec_file(path)
    return validate(with_overrides(data, preset, sets), path)
