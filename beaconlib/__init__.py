"""Beacon Lab's science core, and the spec and result models the service and the worker
share. This facade is what they import (``from beaconlib import parse_spec``); the
subpackages show the design:

- ``beaconlib.sim``: the shared simulator (maps, wall crossings, the RF model, fixed
  layouts, error-map evaluation);
- ``beaconlib.nbp``: seed 000, placement and channels learned with a neural localizer;
- ``beaconlib.baselines``: kNN fingerprints, kernel-SVM discs and ranging on a fixed layout;
- ``beaconlib.selection``: seed 002, beacon subsets chosen by the Cramér-Rao bound;
- ``beaconlib.network``: seed 003, kernel localization of sensor networks;
- ``beaconlib.survey``: real buildings, surveys of RSS at known points;
- ``beaconlib.placement``: the placement engine (optimized, robust and incremental layouts
  by the RF model's information bound) and the install sheet;
- top level: specs and presets, the result contract, the worker protocol (``protocol``:
  the bodies of the service's worker API and the artifact names), the submit-time checks
  (``runnable``), errors, cooperative stops (``interrupt``) and the runner registry
  (``experiments``).

Dependencies point one way: ``sim`` imports no method package, the method packages import
``sim`` and the top-level models, and ``experiments`` imports them all (tested).

The service never needs torch (~250 MB, seconds to import), so the names that run
experiments (``run_experiment``, ``RUNNERS``, ``environment``) are loaded on first use; all
others are imported here. Depends on numpy, torch, scipy, scikit-learn, pydantic,
svgelements and ezdxf (drawings) and Pillow (PNG masks) only."""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

# the worker protocol as a namespace (protocol.Claim, protocol.RESULT_FILE): its names are
# the protocol's, not the science's
from beaconlib import protocol
from beaconlib.errors import BeaconLabError, Cancelled, LimitExceeded
from beaconlib.grouping import (
    Member,
    compact_spec,
    config_key,
    config_settings,
    distinguishing_settings,
    group_key,
)
from beaconlib.grouping import partition as group_specs
from beaconlib.interrupt import stop_when
from beaconlib.limits import ReadLimits
from beaconlib.overrides import parse_assignment, parse_value, set_path
from beaconlib.palette import CHANNEL_COLOURS, channel_colour
from beaconlib.placement.sheet import sheet_csv, sheet_rows
from beaconlib.presets import PRESETS
from beaconlib.results import (
    BeaconOut,
    GridOut,
    PlacementOut,
    ResultDocument,
    clean,
    result_document,
    result_json_schema,
    validate_result,
)
from beaconlib.runnable import check_runnable
from beaconlib.sim.maps import (
    BUILTIN_MAPS,
    FloorPlan,
    from_dict,
    load_map,
    map_format_of,
    parse_nbp,
)
from beaconlib.sim.occupancy import from_occupancy, read_occ
from beaconlib.specs import ExperimentSpec, format_validation_error, parse_spec, spec_json_schema
from beaconlib.states import JobState, Outcome
from beaconlib.survey.csv_format import read_survey, write_survey
from beaconlib.survey.dataset import Survey
from beaconlib.survey.tetam import read_tetam
from beaconlib.survey_spec import SurveySpec, dataset_ref, keep_range
from beaconlib.sweeps import MAX_SWEEP_POINTS
from beaconlib.sweeps import count as sweep_points
from beaconlib.sweeps import expand as expand_sweep
from beaconlib.version import __version__

if TYPE_CHECKING:
    from beaconlib.experiments import RUNNERS, environment, run_experiment, run_group
    from beaconlib.sim.drawings import from_dxf, from_svg
    from beaconlib.sim.masks import from_png, picture_like
    from beaconlib.survey.fit import PathLossFit, fit_path_loss, rf_model
    from beaconlib.survey.run import load_dataset

__all__ = [
    "MAX_SWEEP_POINTS",
    "dataset_ref",
    "expand_sweep",
    "group_key",
    "compact_spec",
    "config_key",
    "config_settings",
    "distinguishing_settings",
    "group_specs",
    "run_group",
    "sweep_points",
    "BeaconLabError",
    "BeaconOut",
    "BUILTIN_MAPS",
    "Cancelled",
    "CHANNEL_COLOURS",
    "ExperimentSpec",
    "FloorPlan",
    "GridOut",
    "JobState",
    "Member",
    "Outcome",
    "LimitExceeded",
    "PathLossFit",
    "PlacementOut",
    "PRESETS",
    "ReadLimits",
    "ResultDocument",
    "RUNNERS",
    "Survey",
    "SurveySpec",
    "__version__",
    "channel_colour",
    "check_runnable",
    "clean",
    "environment",
    "fit_path_loss",
    "keep_range",
    "load_dataset",
    "rf_model",
    "format_validation_error",
    "from_dict",
    "from_dxf",
    "from_occupancy",
    "from_png",
    "from_svg",
    "load_map",
    "map_format_of",
    "picture_like",
    "parse_assignment",
    "parse_nbp",
    "parse_spec",
    "parse_value",
    "read_occ",
    "read_survey",
    "read_tetam",
    "result_document",
    "result_json_schema",
    "run_experiment",
    "set_path",
    "spec_json_schema",
    "stop_when",
    "validate_result",
    "write_survey",
    "protocol",
    "sheet_csv",
    "sheet_rows",
]
_LAZY = {
    "RUNNERS": "beaconlib.experiments",
    "environment": "beaconlib.experiments",
    "run_experiment": "beaconlib.experiments",
    "run_group": "beaconlib.experiments",
    "PathLossFit": "beaconlib.survey.fit",
    "fit_path_loss": "beaconlib.survey.fit",
    "rf_model": "beaconlib.survey.fit",
    "load_dataset": "beaconlib.survey.run",
    # the drawing and image readers (ezdxf, svgelements, Pillow: a third of a second) load
    # when a drawing or a mask is read, so a command line that reads none starts at once
    "from_dxf": "beaconlib.sim.drawings",
    "from_svg": "beaconlib.sim.drawings",
    "from_png": "beaconlib.sim.masks",
    "picture_like": "beaconlib.sim.masks",
}


def __getattr__(name: str):
    """PEP 562: the torch-importing names (and the drawing readers), loaded when first asked for (not to dodge a
    cycle: ``beaconlib.experiments`` imports nothing of this module)."""
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'beaconlib' has no attribute {name!r}")
