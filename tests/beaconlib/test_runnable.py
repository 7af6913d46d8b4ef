"""``check_runnable``: the one decision whether a spec can run on a map, and the spec
models' bounds on strings and non-finite numbers."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import types
import typing
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ValidationError

from beaconlib.baselines.sizes import MAX_FINGERPRINTS
from beaconlib.errors import BeaconLabError
from beaconlib.runnable import check_runnable
from beaconlib.sim.maps import FloorPlan, from_dict, grid_sites, load_map
from beaconlib.specs import ExperimentSpec, parse_spec

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def example_specs():
    for path in sorted(EXAMPLES.glob("*.json")):
        yield path.name, json.loads(path.read_text())
    for path in sorted((EXAMPLES / "studies").glob("*.json")):
        study = json.loads(path.read_text())
        for key, values in study["sweep"].items():
            for value in values:
                spec = json.loads(json.dumps(study["spec"]))
                *parents, leaf = key.split(".")
                node = spec
                for part in parents:
                    node = node.setdefault(part, {})
                node[leaf] = value
                yield f"{path.name}:{key}={value}", spec


def refused(data: dict, plan: FloorPlan | None = None) -> BeaconLabError:
    with pytest.raises(BeaconLabError) as info:
        check_runnable(parse_spec(data), plan)
    return info.value


FIXED = {"kind": "fixed"}


def big_map(width: float, sites: int = 25) -> FloorPlan:
    side = int(math.sqrt(sites))
    return FloorPlan("big", width, width, np.zeros((0, 4)), grid_sites(width, width, side, side))


# -- the spec models' bounds ------------------------------------------------------------------
def float_paths(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Dotted paths of every float field of ``model`` (lists of models indexed by 0)."""
    paths = []
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        for arg in _flatten(info.annotation):
            if isinstance(arg, type) and issubclass(arg, BaseModel):
                paths += float_paths(arg, f"{path}.")
            elif arg is float:
                paths.append(path)
            elif typing.get_origin(arg) is list:
                for inner in _flatten(typing.get_args(arg)[0]):
                    if isinstance(inner, type) and issubclass(inner, BaseModel):
                        paths += float_paths(inner, f"{path}.0.")
    return sorted(set(paths))


def _flatten(annotation):
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _flatten(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [a for arg in typing.get_args(annotation) for a in _flatten(arg)]
    return [annotation]


def with_value(path: str, value) -> dict:
    data: dict = {"placement": {"kind": "fixed", "beacons": [{"x": 0.1, "y": 0.1, "channel": 0}]}}
    node = data
    *parents, leaf = path.split(".")
    for i, part in enumerate(parents):
        if part == "0":
            node = node[0]
            continue
        # a list of beacons (placement.beacons, placement.locked) where the path goes on with 0
        node = node.setdefault(part, [{"x": 0.1, "y": 0.1, "channel": 0}] if parents[i + 1:i + 2] == ["0"] else {})
    node[leaf] = value
    return data


FLOAT_PATHS = float_paths(ExperimentSpec)


@pytest.mark.parametrize(("name", "data"), list(example_specs()), ids=lambda v: v if isinstance(v, str) else "")
def test_every_example_spec_is_runnable(name, data):
    spec = parse_spec(data)
    started = time.process_time()  # CPU time, not the wall clock of a busy machine
    check_runnable(spec, None)  # built-in maps resolve by name
    if spec.kind == "localization":
        check_runnable(spec, load_map(spec.map))
    assert time.process_time() - started < 0.5  # milliseconds in practice


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_check_runnable_needs_neither_torch_nor_sklearn():
    code = ("import sys, json; from beaconlib.runnable import check_runnable; from beaconlib.results import "
            "validate_result; from beaconlib.specs import parse_spec; "
            "check_runnable(parse_spec(json.load(open(sys.argv[1])))); "
            "assert 'torch' not in sys.modules and 'sklearn' not in sys.modules, 'heavy import'")
    for example in ("human_knn_map1.json", "network_coarse.json", "selection_floorplan_map1.json"):
        out = subprocess.run([sys.executable, "-c", code, str(EXAMPLES / example)], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("layout", ["nbp:../../etc/passwd", "nbp:beacon99", "nbp:", "hexagon", "../grid", "GRID"])
@pytest.mark.parametrize("kind", ["fixed", "learned"])
def test_unknown_layout_names_are_refused(layout, kind):
    assert refused({"placement": {"kind": kind, "layout": layout, "count": 4}}).field == "placement.layout"


def test_unknown_layout_in_the_floorplan_study():
    err = refused({"kind": "beacon-selection", "placement": {"layout": "nbp:/etc/passwd"},
                   "selection": {"study": "floorplan"}})
    assert err.field == "placement.layout"


def test_layout_and_spec_channel_counts_must_agree():
    err = refused({"channels": 4, "placement": {**FIXED, "layout": "nbp:beacon9"}})
    assert err.field == "channels" and "8 channels" in err.message


@pytest.mark.parametrize("layout", ["grid", "perimeter", "random"])
def test_generators_need_a_count(layout):
    assert refused({"placement": {**FIXED, "layout": layout}}).field == "placement.count"


def test_random_layout_count_cannot_exceed_the_sites():
    assert refused({"placement": {**FIXED, "layout": "random", "count": 626}}).field == "placement.count"
    check_runnable(parse_spec({"placement": {**FIXED, "layout": "random", "count": 625}}))


def test_explicit_beacons_must_be_given_and_lie_on_the_map():
    assert refused({"placement": {**FIXED, "beacons": []}}).field == "placement.beacons"
    outside = [{"x": 0.5, "y": 0.5, "channel": 0}, {"x": 1.5, "y": 0.5, "channel": 1}]
    assert refused({"placement": {**FIXED, "beacons": outside}}).field == "placement.beacons.1"


def test_a_layout_must_fit_the_map():
    small = from_dict({"width": 0.5, "height": 0.5, "walls": [], "sites": {"nx": 5, "ny": 5}})
    assert refused({"map": "small", "placement": {**FIXED, "layout": "nbp:beacon9"}}, small).field.startswith(
        "placement.beacons.")


def test_budget_cannot_exceed_the_sites():
    assert refused({"placement": {"budget": 626}}).field == "placement.budget"


def test_ranging_needs_one_beacon_per_channel():
    data = {"placement": {**FIXED, "layout": "perimeter", "count": 9}, "inference": {"kind": "ranging"}}
    assert refused(data).field == "placement"
    two_on_one_site = [{"x": 0.1, "y": 0.1, "channel": c} for c in range(7)] + [{"x": 0.101, "y": 0.1, "channel": 7}]
    snapped = {"channels": 8, "placement": {**FIXED, "beacons": two_on_one_site, "snap": True},
               "inference": {"kind": "ranging"}}
    assert refused(snapped).field == "placement"  # snapping merges the last two beacons


def test_knn_database_size_limit():
    err = refused({"placement": {**FIXED, "layout": "nbp:beacon9"},
                   "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.0006, "fingerprint_draws": 100}}})
    assert err.field == "inference.knn" and f"{MAX_FINGERPRINTS:,}" in err.message


def test_error_maps_are_bounded_by_the_result_contract():
    err = refused({"map": "big", "placement": {**FIXED, "layout": "perimeter", "count": 4},
                   "inference": {"kind": "ranging"}, "channels": 4, "evaluation": {"step": 0.01}}, big_map(20.0))
    assert err.field == "evaluation.step" and "1000" in err.message
    for offset in (2.0, 1e308):
        assert refused({"preset": "smoke", "evaluation": {"offset": offset}}).field == "evaluation.offset"
    err = refused({"kind": "beacon-selection", "map": "big", "placement": {**FIXED, "layout": "grid", "count": 9},
                   "selection": {"study": "floorplan", "grid_step": 0.005}}, big_map(10.0))
    assert err.field == "selection.grid_step"


def test_grids_must_hold_a_point():
    tiny = big_map(0.004, 4)
    assert refused({"map": "tiny", "preset": "smoke", "evaluation": {"offset": 0.001, "step": 0.01},
                    "training": {"lattice_step": 0.01}}, tiny).field == "training.lattice_step"
    err = refused({"kind": "beacon-selection", "map": "tiny", "placement": {**FIXED, "layout": "grid", "count": 4},
                   "selection": {"study": "floorplan", "grid_step": 0.01}}, tiny)
    assert err.field == "selection.grid_step"


def test_training_history_and_snapshots_are_bounded():
    err = refused({"training": {"iterations": 10_000_000, "log_every": 1}})
    assert err.field == "training.log_every"
    check_runnable(parse_spec({"training": {"iterations": 10_000_000, "log_every": 10}}))
    err = refused({"training": {"iterations": 1_000_000, "log_every": 100, "snapshot_every": 1}})
    assert err.field == "training.snapshot_every"


def test_precomputed_tables_are_bounded():
    plan = big_map(1.0, 10_000)
    err = refused({"map": "big", "training": {"lattice_step": 0.001}, "evaluation": {"step": 0.01}}, plan)
    assert err.field == "training.lattice_step" and "GiB" in err.message
    err = refused({"map": "big", "placement": {**FIXED, "layout": "grid", "count": 10_000},
                   "inference": {"kind": "kernel-svm", "svm": {"samples": 200_000}}}, plan)
    assert err.field == "inference.svm.samples"
    err = refused({"map": "big", "preset": "smoke", "evaluation": {"step": 0.001, "offset": 0.0005}}, plan)
    assert err.field == "evaluation.step" and "GiB" in err.message
    check_runnable(parse_spec({"preset": "paper", "evaluation": {"step": 0.001, "draws": 1000, "block": 1}}))


def test_maps_are_needed_and_only_built_in_names_resolve_without_one():
    for data in ({"map": "stored-map"},
                 {"kind": "beacon-selection", "map": "/etc/passwd", "placement": {"layout": "nbp:beacon6"},
                  "selection": {"study": "floorplan"}}):
        assert refused(data).field == "map"
    # the fig3 study and network runs need no map, whatever ``map`` says
    check_runnable(parse_spec({"kind": "beacon-selection", "map": "stored-map"}))
    check_runnable(parse_spec({"kind": "network-localization", "map": "stored-map"}))


def test_the_floorplan_study_needs_a_placement():
    err = refused({"kind": "beacon-selection", "selection": {"study": "floorplan"}})
    assert err.field == "placement.layout"


def test_network_checks():
    assert refused({"kind": "network-localization", "network": {"base_sensors": 20}}).field == "network.base_sensors"
    # a region that holds every base sensor (or none) leaves nothing to classify
    err = refused({"kind": "network-localization", "network": {"study": "coarse", "region_radius": 100.0}})
    assert err.field == "network.region_radius"
    err = refused({"kind": "network-localization", "network": {"signal_csv": "s.csv"}})
    assert err.field == "network.base_positions_csv"


def test_the_float_walk_finds_the_fields_it_should():
    for path in ("placement.beacons.0.x", "placement.beacons.0.y", "placement.init_none_bias", "propagation.beta",
                 "training.momentum", "inference.svm.gamma", "network.tau", "evaluation.offset"):
        assert path in FLOAT_PATHS
    assert len(FLOAT_PATHS) > 40


@pytest.mark.parametrize("path", FLOAT_PATHS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_every_float_field_refuses_nan_and_infinity(path, value):
    with pytest.raises(ValidationError) as info:
        parse_spec(with_value(path, value))
    assert any(".".join(str(p) for p in err["loc"]).startswith(path) for err in info.value.errors()), \
        info.value.errors()


@pytest.mark.parametrize(("path", "limit"), [("placement.layout", 100), ("network.signal_csv", 1000),
                                             ("network.base_positions_csv", 1000), ("name", 200), ("map", 500)])
def test_strings_are_bounded(path, limit):
    parse_spec(with_value(path, "g" * limit))
    with pytest.raises(ValidationError) as info:
        parse_spec(with_value(path, "g" * (limit + 1)))
    assert [".".join(map(str, e["loc"])) for e in info.value.errors()] == [path]


def test_fig3_deployments_must_be_drawable_and_the_optimum_fit():
    def fig3(**selection):
        return {"kind": "beacon-selection", "selection": selection}

    for selection in ({"nodes": 1000}, {"nodes": 100}, {"nodes": 41, "beacons_in_range": 3},
                      {"nodes": 100, "beacons_in_range": None}):
        assert refused(fig3(**selection)).field == "selection.beacons_in_range", selection
    for selection in ({}, {"nodes": 60}, {"nodes": 41, "beacons_in_range": 3, "trials": 1000},
                      {"nodes": 60, "beacons_in_range": None}, {"nodes": 100, "beacons_in_range": None, "c_max": 4}):
        check_runnable(parse_spec(fig3(**selection)))
