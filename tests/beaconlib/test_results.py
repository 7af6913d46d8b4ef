"""The result contract: every real result validates, forged ones are refused by path."""

import copy
import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from beaconlib.experiments import run_experiment
from beaconlib.network.kernels import signal_matrix
from beaconlib.network.sensors import unit_grid
from beaconlib.results import result_document, result_json_schema, validate_result
from beaconlib.specs import parse_spec

SPECS = {
    "learned": {"preset": "smoke", "training": {"iterations": 40, "log_every": 10}},
    "fixed-learned": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                      "training": {"iterations": 20}},
    "knn": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
            "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.04}}},
    "kernel-svm": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                   "inference": {"kind": "kernel-svm", "svm": {"samples": 300, "discs_per_side": 3}}},
    "ranging": {"preset": "smoke", "placement": {"kind": "fixed", "layout": "perimeter", "count": 8},
                "inference": {"kind": "ranging", "ranging": {"samples": 300}}},
    "fig3": {"kind": "beacon-selection", "selection": {"trials": 100}},
    "floorplan": {"kind": "beacon-selection", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                  "selection": {"study": "floorplan", "grid_step": 0.1}},
    "network-fine": {"kind": "network-localization", "network": {"base_sensors": 36, "unknown_per_side": 6}},
    "network-coarse": {"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 100, "unknown_per_side": 10, "sigma": 1.0, "tau": 0.0}},
}


@pytest.fixture(scope="module")
def documents(tmp_path_factory):
    docs = {name: result_document(run_experiment(parse_spec(data))) for name, data in SPECS.items()}
    # a measured signal matrix: no truth for the unknown sensors
    tmp = tmp_path_factory.mktemp("csv")
    rng = np.random.default_rng(2)
    base, unknown = unit_grid(6, 10.0), rng.uniform(1, 9, (12, 2))
    np.savetxt(tmp / "s.csv", signal_matrix(np.vstack([base, unknown]), "gaussian", 2.0, 0.01, rng), delimiter=",")
    np.savetxt(tmp / "b.csv", base, delimiter=",")
    for study in ("fine", "coarse"):
        spec = parse_spec({"kind": "network-localization", "network": {
            "study": study, "signal_csv": str(tmp / "s.csv"), "base_positions_csv": str(tmp / "b.csv"),
            "discs_per_side": 3, "region_radius": 4.0}})
        docs[f"network-{study}-csv"] = result_document(run_experiment(spec))
    return docs


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_every_kind_of_real_result_validates(documents):
    assert len(documents) == len(SPECS) + 2
    for name, doc in documents.items():
        parsed = validate_result(json.loads(json.dumps(doc)))  # as the service receives it
        assert parsed.kind == doc["kind"], name
    assert documents["learned"]["history"]["iteration"] == [10, 20, 30, 40]
    assert documents["floorplan"]["crlb_maps"] and documents["fig3"]["curve"]


def test_the_json_schema_exports():
    schema = result_json_schema()
    assert "metrics" in schema["properties"] and schema["additionalProperties"] is False


def forged(documents, name="learned"):
    return copy.deepcopy(documents[name])


def refusal(doc) -> list[str]:
    with pytest.raises(ValidationError) as info:
        validate_result(doc)
    return [".".join(str(p) for p in err["loc"]) for err in info.value.errors()]


@pytest.mark.parametrize(("path", "value"), [
    ("metrics.rmse", -1.0), ("metrics.max_error", -0.5), ("metrics.p90_error", -1e-9),
    ("metrics.final_mse", -2.0), ("metrics.rmse", math.nan), ("metrics.mean_error", math.inf),
    ("metrics.rmse", "0.1"), ("metrics.rmse", [0.1]), ("metrics.rmse", True), ("metrics.eval_points", 2**60),
    ("metrics.num_beacons", 2**70), ("metrics.num_beacons", -1), ("metrics.num_beacons", 3.5),
    ("metrics.num_beacons", 2**31), ("metrics.num_beacons", "9"),
])
def test_forged_metrics_are_refused(documents, path, value):
    doc = forged(documents)
    doc["metrics"][path.split(".")[1]] = value
    assert refusal(doc) == [path]


@pytest.mark.parametrize("iterations", [
    ["10", "20", "30", "40"], [10, 20, 30, 1e30], [10, 20, 40, 30], [-10, 20, 30, 40], [10, 10, 30, 40],
    [10, 20, 30, 2**62 + 1], [10, 20, 30, 40.5], [True, 20, 30, 40], [10, 20, 30, None], [10, 20, math.nan, 40],
])
def test_forged_iterations_are_refused(documents, iterations):
    doc = forged(documents)
    doc["history"]["iteration"] = iterations
    assert refusal(doc)[0].startswith("history.iteration")


def test_iterations_up_to_two_to_the_62_are_accepted(documents):
    doc = forged(documents)
    doc["history"]["iteration"] = [0, 1, 2**40, 2**62]
    assert validate_result(doc).history["iteration"][-1] == 2**62


@pytest.mark.parametrize(("mutate", "path"), [
    (lambda h: h.update(mse=h["mse"][:-1]), "history.mse"),
    (lambda h: h.update(mse=[*h["mse"][:-1], "x"]), "history.mse.3"),
    (lambda h: h.update(mse=[*h["mse"][:-1], math.inf]), "history.mse.3"),
    (lambda h: h.update(mse=3.0), "history.mse"),
    (lambda h: h.update(iteration=list(range(1, 1_000_002)), loss=[0.0] * 1_000_001), "history.iteration"),
])
def test_forged_history_series_are_refused(documents, mutate, path):
    doc = forged(documents)
    mutate(doc["history"])
    assert refusal(doc)[0] == path


def test_the_worker_may_add_how_it_ran_to_the_environment(documents):
    doc = forged(documents)
    doc["environment"].update(threads=2, omp_dynamic="FALSE", mkl_dynamic=None)
    assert validate_result(doc).environment.threads == 2


def test_null_values_in_series_are_missing_values(documents):
    doc = forged(documents)
    doc["history"]["mse"][1] = None  # what a non-finite value is written as
    validate_result(doc)


def grid_case(doc, change):
    grid = doc["error_map"]
    change(grid)
    return doc


@pytest.mark.parametrize(("change", "path"), [
    (lambda g: g["values"].pop(), "error_map"),
    (lambda g: g["values"][0].pop(), "error_map"),
    (lambda g: g["values"][0].__setitem__(0, -0.1), "error_map.values.0.0"),
    (lambda g: g["values"][0].__setitem__(0, math.nan), "error_map.values.0.0"),
    (lambda g: g["values"][0].__setitem__(0, "0.1"), "error_map.values.0.0"),
    (lambda g: g["x"].__setitem__(0, math.inf), "error_map.x.0"),
    (lambda g: g.update(x=[]), "error_map.x"),
    (lambda g: g.update(values=3), "error_map.values"),
    (lambda g: g.update(x=[0.0] * 1001, values=[[0.0] * 1001 for _ in g["y"]]), "error_map.x"),
    (lambda g: g.update(extra=1), "error_map.extra"),
])
def test_forged_error_maps_are_refused(documents, change, path):
    doc = grid_case(forged(documents), change)
    assert refusal(doc)[0].startswith(path)


@pytest.mark.parametrize(("change", "path"), [
    (lambda p: p["beacons"][0].update(x=math.nan), "placement.beacons.0.x"),
    (lambda p: p["beacons"][0].update(y="0.5"), "placement.beacons.0.y"),
    (lambda p: p["beacons"][0].update(channel=8), "placement"),  # channels is 8
    (lambda p: p["beacons"][0].update(channel=256), "placement.beacons.0.channel"),
    (lambda p: p["beacons"][0].update(channel=-1), "placement.beacons.0.channel"),
    (lambda p: p["beacons"][0].update(channel=1.5), "placement.beacons.0.channel"),
    (lambda p: p.update(channels=0), "placement.channels"),
    (lambda p: p.update(beacons={"x": 1}), "placement.beacons"),
])
def test_forged_placements_are_refused(documents, change, path):
    doc = forged(documents, "knn")
    change(doc["placement"])
    assert refusal(doc)[0].startswith(path)


@pytest.mark.parametrize(("change", "path"), [
    (lambda d: d.update(kind="rocket"), "kind"),
    (lambda d: d.update(kind="beacon-selection"), "kind"),  # differs from spec.kind
    (lambda d: d.update(surprise=1), "surprise"),
    (lambda d: d["spec"].update(channels=1000), "spec.channels"),
    (lambda d: d["timing"].update(total_seconds=-1.0), "timing.total_seconds"),
    (lambda d: d["timing"].update(total_seconds=math.nan), "timing.total_seconds"),
    (lambda d: d["timing"].update(total_seconds="1.5"), "timing.total_seconds"),
    (lambda d: d["timing"].update(total_seconds=True), "timing.total_seconds"),
    (lambda d: d["environment"].update(seed="0"), "environment.seed"),
    (lambda d: d["environment"].update(threads=0), "environment.threads"),
    (lambda d: d["environment"].update(omp_dynamic={"nested": 1}), "environment.omp_dynamic"),
    (lambda d: d["environment"].update(note="x" * 201), "environment.note"),
    (lambda d: d["metrics"].update({"m" * 201: 1.0}), "metrics"),
    (lambda d: d.update(metrics=[1.0]), "metrics"),
    (lambda d: d.pop("history"), "history"),
])
def test_forged_documents_are_refused(documents, change, path):
    doc = forged(documents)
    change(doc)
    assert refusal(doc)[0].startswith(path)


@pytest.mark.parametrize(("name", "change", "path"), [
    ("fig3", lambda d: d["curve"].update(trials_per_c=d["curve"]["trials_per_c"][:-1]), "curve.trials_per_c"),
    ("fig3", lambda d: d["curve"]["global-nearest"].__setitem__(0, "x"), "curve.global-nearest.0"),
    ("floorplan", lambda d: next(iter(d["crlb_maps"].values()))["values"].pop(), "crlb_maps"),
    ("network-fine", lambda d: d["estimates"]["estimated"].__setitem__(0, [1.0]), "estimates.estimated.0"),
    ("network-fine", lambda d: d["estimates"]["estimated"].__setitem__(0, [math.inf, 1.0]), "estimates.estimated.0"),
    ("network-coarse", lambda d: d["estimates"]["inside_predicted"].__setitem__(0, 1), "estimates.inside_predicted.0"),
    ("network-coarse", lambda d: d["estimates"].update(guess=[]), "estimates.guess"),
])
def test_forged_study_outputs_are_refused(documents, name, change, path):
    doc = forged(documents, name)
    change(doc)
    assert refusal(doc)[0].startswith(path)
