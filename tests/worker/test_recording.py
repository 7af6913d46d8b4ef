"""The run recordings, written by real runs on a small plan and read back from the .rrd:
beacons on every fixed layout, one entity and one colour per series, and a blueprint with
the beacons over the error map and its colour bar in one view, a plot per scale, no view
for what the run does not have and none of an entity without data, the time cursor
following the newest data."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rrc

from beaconlib import channel_colour, from_dict, parse_spec, write_survey
from tests.beaconlib.survey.conftest import synthetic_survey
from tests.worker.helpers import run_cli
from worker.runner import run_spec


def entity_rows(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for chunk in rrc.RrdReader(str(path)).store().stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return counts


TINY = {"name": "tiny", "width": 1.0, "height": 0.5, "walls": [[0.5, 0.0, 0.5, 0.3], [0.0, 0.25, 0.3, 0.25]],
        "sites": {"nx": 6, "ny": 3}}


SPECS = {
    "learned": {"preset": "smoke", "channels": 3, "training": {"iterations": 100, "log_every": 10,
                                                               "snapshot_every": 50}},
    "knn": {"preset": "smoke", "channels": 3, "placement": {"kind": "fixed", "layout": "grid", "count": 6},
            "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.05}}},
    "selection": {"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}},
    "optimized": {"preset": "smoke", "channels": 3, "placement": {"kind": "optimized", "count": 4},
                  "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.05}}},
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """name -> (outcome, recording path): each run takes a second or two on the small plan."""
    tmp, plan = tmp_path_factory.mktemp("recordings"), from_dict(TINY)
    out = {}
    for name, spec in SPECS.items():
        spec = parse_spec(spec)
        outcome = run_spec(spec, tmp / name, plan=plan if spec.needs_map else None)
        out[name] = (outcome, outcome.recording_path)
    return out


def chunks(path: Path) -> dict[str, list]:
    """entity path -> its chunks in the recording."""
    out: dict[str, list] = {}
    for chunk in rrc.RrdReader(str(path)).store().stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def column(chunk_list, name: str):
    """The values of component column ``name`` (e.g. ``Points2D:positions``), chunks in order."""
    values = []
    for chunk in chunk_list:
        batch = chunk.to_record_batch()
        if name in batch.schema.names:
            values += batch.column(name).to_pylist()
    return values


def views(path: Path) -> list[dict]:
    """The blueprint's views: class (``2D``, ``TimeSeries``), display name, contents query."""
    reader = rrc.RrdReader(str(path))
    (blueprint,) = reader.blueprints()
    found: dict[str, dict] = {}
    for chunk in reader.store(store=blueprint).stream():
        parts = chunk.entity_path.split("/")
        if parts[1] != "view" or len(parts) > 4:
            continue
        batch = chunk.to_record_batch()
        row = {n.split(":")[-1]: batch.column(n).to_pylist()[0] for n in batch.schema.names if ":" in n}
        found.setdefault(parts[2], {}).update(row)
    return [{"class": v["class_identifier"][0], "name": v["display_name"][0], "contents": v.get("query", [])}
            for v in found.values()]


def time_panel(path: Path) -> dict:
    """The time panel's blueprint components, from all its chunks."""
    reader = rrc.RrdReader(str(path))
    found = {}
    for chunk in reader.store(store=reader.blueprints()[0]).stream():
        if chunk.entity_path == "/time_panel":
            batch = chunk.to_record_batch()
            found.update({n.split(":")[-1]: batch.column(n).to_pylist()[0] for n in batch.schema.names if ":" in n})
    return found


def rgba(colour) -> int:
    r, g, b = colour
    return (r << 24) | (g << 16) | (b << 8) | 255


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_recording_reads_back_with_entities_and_rows(learned_run):
    out, _ = learned_run
    path = out / "recording.rrd"
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(path)],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    rows = entity_rows(path)
    # 20 logged points + one static SeriesLines style row per series
    assert rows["/metrics/loss"] == 21 and rows["/metrics/beacons"] == 21 and rows["/metrics/alpha"] == 21
    assert rows["/map/walls"] == 1 and rows["/map/sites"] == 1
    assert rows["/map/beacons"] == 200 // 50  # one placement snapshot every 50 iterations
    assert "/map/error_map" in rows


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_baseline_and_study_recordings(tmp_path):
    knn = tmp_path / "knn.json"
    knn.write_text(json.dumps({"preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon6"},
                               "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.04}}}))
    assert run_cli("run", str(knn), "--out", str(tmp_path / "knn"), "-q").returncode == 0
    rows = entity_rows(tmp_path / "knn" / "recording.rrd")
    assert rows["/curves/knn/validation_rmse"] == 4 + 1 and rows["/map/beacons"] == 1
    sel = tmp_path / "sel.json"
    sel.write_text(json.dumps({"kind": "beacon-selection", "selection": {"trials": 20, "c_max": 5}}))
    assert run_cli("run", str(sel), "--out", str(tmp_path / "sel"), "-q").returncode == 0
    rows = entity_rows(tmp_path / "sel" / "recording.rrd")
    assert rows["/curves/local-crlb"] == 3 + 1 and rows["/curves/global-crlb"] == 3 + 1
    doc = json.loads((tmp_path / "sel" / "result.json").read_text())
    assert doc["curve"]["c"] == [3, 4, 5]


@pytest.mark.slow  # starts a process (docs/testing.md)
@pytest.mark.parametrize("name", list(SPECS))
def test_recordings_verify(runs, name):
    rerun = Path(sys.executable).parent / "rerun"
    res = subprocess.run([str(rerun), "rrd", "verify", str(runs[name][1])], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_a_knn_recording_shows_its_beacons_on_every_timeline(runs):
    outcome, path = runs["knn"]
    beacons = outcome.result["placement"]["beacons"]
    rows = chunks(path)
    # static: visible on timeline k, the run's other timeline (once only on "iteration")
    assert [c.is_static for c in rows["/map/beacons"]] == [True]
    (positions,) = column(rows["/map/beacons"], "Points2D:positions")
    assert len(positions) == len(beacons) == 6
    assert np.allclose(positions, [[b["x"], TINY["height"] - b["y"]] for b in beacons], atol=1e-6)
    (ids,) = column(rows["/map/beacons"], "Points2D:class_ids")
    assert ids == [b["channel"] for b in beacons]
    (legend,) = column(rows["/map/channel_legend"], "Points2D:class_ids")
    assert legend == sorted({b["channel"] for b in beacons})
    (sites,) = column(rows["/map/sites"], "Points2D:positions")
    (radius,) = column(rows["/map/sites"], "Points2D:radii")[0]
    assert len(sites) == 18 and radius >= 0.004  # candidate sites large enough to see


def test_a_learned_recording_has_one_entity_and_one_colour_per_series(runs):
    outcome, path = runs["learned"]
    history = outcome.result["history"]
    rows = chunks(path)
    plotted = ["log10_loss", "log10_mse", "alpha", "lambda", "entropy", "beacons"]
    for name in ["loss", "mse", *plotted]:
        chunk_list = rows[f"/metrics/{name}"]
        scalars = [v[0] for v in column(chunk_list, "Scalars:scalars")]
        assert len(scalars) == len(history["iteration"]) == 10, name
    for name in ("loss", "mse"):
        logged = [v[0] for v in column(rows[f"/metrics/log10_{name}"], "Scalars:scalars")]
        assert np.allclose(logged, np.log10(history[name]))
    colours = {name: column(rows[f"/metrics/{name}"], "SeriesLines:colors")[0][0] for name in plotted}
    assert len(set(colours.values())) == len(plotted), colours  # beacons and entropy apart too
    # the beacons move: snapshots on timeline iteration, and every channel on the legend
    assert all("iteration" in c.timeline_names and not c.is_static for c in rows["/map/beacons"])
    assert sum(c.num_rows for c in rows["/map/beacons"]) == 2
    (legend,) = column(rows["/map/channel_legend"], "Points2D:class_ids")
    used = {b["channel"] for _, p in outcome.snapshots for b in p["beacons"]}
    assert legend == sorted(used)


def shown_entities_have_data(path: Path, found: list[dict]) -> None:
    """Every entity a view names (its globs aside) holds rows in the recording."""
    rows = entity_rows(path)
    named = {entry for v in found for entry in v["contents"] if not entry.endswith("/**")}
    assert named and all(rows.get(entity, 0) > 0 for entity in named), {e: rows.get(e, 0) for e in named}


def test_the_learned_blueprint_shows_the_curves_and_the_beacons_over_the_error_map(runs):
    _, path = runs["learned"]
    found = views(path)
    plots = {v["name"]: v["contents"] for v in found if v["class"] == "TimeSeries"}
    assert sorted(map(sorted, plots.values())) == sorted([
        ["/metrics/log10_loss", "/metrics/log10_mse"], ["/metrics/alpha"], ["/metrics/lambda"],
        ["/metrics/entropy"], ["/metrics/beacons"],
        ["/placement/failures/failed_bound", "/placement/failures/failed_rmse"]])  # each beacon failed in turn
    assert not any(name.lower().startswith("curves") for name in plots)  # nothing on c or k here
    # one floor plan: the beacons and their channels' legend over the error map and its colour bar
    ((name, plan_view),) = [(v["name"], v["contents"]) for v in found if v["class"] == "2D"]
    assert name == "Beacons on the error map: RMSE (map units)"
    assert {"/map/error_map", "/legends/map/error_map/**", "/map/walls", "/map/beacons",
            "/map/channel_legend"} <= set(plan_view)
    shown_entities_have_data(path, found)
    panel = time_panel(path)
    assert panel["timeline"] == ["iteration"] and panel["play_state"] == [3]  # following: the newest data


def test_the_knn_blueprint_has_its_curve_and_the_beacons_but_no_training_plots(runs):
    _, path = runs["knn"]
    found = views(path)
    assert sorted(v["contents"] for v in found if v["class"] == "TimeSeries") == [
        ["/curves/knn/validation_rmse"], ["/placement/failures/failed_rmse", "/placement/failures/failed_bound"]]
    (spatial,) = [v for v in found if v["class"] == "2D"]
    assert {"/map/error_map", "/legends/map/error_map/**", "/map/beacons"} <= set(spatial["contents"])
    shown_entities_have_data(path, found)
    assert time_panel(path)["timeline"] == ["k"]


def test_the_error_map_has_a_colour_bar_with_its_range(runs):
    outcome, path = runs["knn"]
    rows = chunks(path)
    values = np.array(outcome.result["error_map"]["values"], dtype=float)
    ((image_range,),) = column(rows["/map/error_map"], "DepthImage:depth_range")
    ((ramp_range,),) = column(rows["/legends/map/error_map/ramp"], "DepthImage:depth_range")
    assert ramp_range == image_range
    assert math.isclose(image_range[0], np.nanmin(values), rel_tol=1e-5)
    assert math.isclose(image_range[1], np.nanquantile(values, 0.99), rel_tol=1e-5)
    (labels,) = column(rows["/legends/map/error_map/ticks"], "Points2D:labels")
    assert labels[-1] == f"{image_range[0]:.3g}" and labels[0].endswith(f"{image_range[1]:.3g}")
    (title,) = column(rows["/legends/map/error_map/title"], "Points2D:labels")
    assert title == ["RMSE (map units)"]


def test_a_study_without_a_map_shows_only_its_curves(runs):
    _, path = runs["selection"]
    found = views(path)
    assert all(v["class"] == "TimeSeries" for v in found)
    plots = {v["name"]: sorted(v["contents"]) for v in found}
    algorithms = ("global-crlb", "global-nearest", "local-nearest", "local-crlb")
    assert plots == {
        "CRLB / optimum vs c": sorted(f"/curves/{a}{s}" for a in algorithms for s in ("", "_ci_low", "_ci_high")),
        "median CRLB / optimum vs c": sorted(f"/curves/{a}_median" for a in algorithms),
        "trials per c": ["/curves/trials_per_c"],
    }
    rows = chunks(path)
    colours = [column(rows[p], "SeriesLines:colors")[0][0] for p in plots["CRLB / optimum vs c"]]
    assert len(set(colours)) == 4
    assert time_panel(path)["timeline"] == ["c"]


def test_beacons_and_legend_take_the_channel_colours_of_the_pictures(runs):
    _, path = runs["knn"]
    ((context,),) = column(chunks(path)["/map"], "AnnotationContext:context")
    colours = {entry["class_id"]: entry["class_description"]["info"]["color"] for entry in context}
    assert colours == {c: rgba(channel_colour(c)) for c in range(3)}


def test_a_survey_recording_has_the_transmitters_and_test_points_coloured_by_error(tmp_path):
    write_survey(synthetic_survey(0, points=60), tmp_path / "points.csv", tmp_path / "transmitters.csv")
    spec = parse_spec({"kind": "survey", "survey": {"dataset": str(tmp_path), "methods": ["knn"],
                                                   "split": {"by": "group", "train": ["day1"], "test": ["day2"]}}})
    outcome = run_spec(spec, tmp_path / "run")
    found = chunks(outcome.recording_path)
    assert len(column(found["/map/transmitters"], "Points2D:positions")[0]) == 6
    colours = column(found["/map/test_points"], "Points2D:colors")[0]
    assert len(colours) == 30 and len(set(colours)) > 5  # one colour per error, not one for all
    (plan_view,) = [v for v in views(outcome.recording_path) if v["name"] == "Beacons on the error map: mean error (m)"]
    assert {"/map/error_map", "/map/transmitters", "/map/test_points"} <= set(plan_view["contents"])


def test_a_survey_recording_has_the_fit_residual_map_and_the_keep_k_curves(tmp_path):
    write_survey(synthetic_survey(0, points=80), tmp_path / "points.csv", tmp_path / "transmitters.csv")
    spec = parse_spec({"kind": "survey", "survey": {
        "dataset": str(tmp_path), "methods": ["weighted-knn"],
        "split": {"by": "group", "train": ["day1"], "test": ["day2"]},
        "keep": {"k_min": 3, "selectors": ["crlb-greedy", "random"], "draws": 3}}})
    outcome = run_spec(spec, tmp_path / "run")
    found, rows = chunks(outcome.recording_path), entity_rows(outcome.recording_path)
    assert "/survey/fit_residual" in found and "/legends/survey/fit_residual/ramp" in found
    ticks = column(found["/legends/survey/fit_residual/ticks"], "Points2D:labels")[0]
    assert float(ticks[0]) == -float(ticks[2]) > 0 and ticks[1] == "0"  # symmetric about 0 dB
    keep = outcome.result["survey"]["keep"]["curves"]
    for selector in ("crlb-greedy", "random"):  # k = 3..6 of the 6 transmitters, one row per k
        assert rows[f"/curves/keep/keep_{selector}"] == len(keep[selector]["k"]) + 1 == 5
        values = column(found[f"/curves/keep/keep_{selector}"], "Scalars:scalars")
        assert [v[0] for v in values if v] == pytest.approx(keep[selector]["mean_error"])
    plots = {v["name"]: sorted(v["contents"]) for v in views(outcome.recording_path) if v["class"] == "TimeSeries"}
    assert plots["keep k transmitters: mean error on the test points (m)"] == [
        "/curves/keep/keep_crlb-greedy", "/curves/keep/keep_random"]
    names = [v["name"] for v in views(outcome.recording_path)]
    assert "Fit residual: measured - model (dB)" in names and "Beacons on the error map: mean error (m)" in names


def test_an_optimized_recording_plots_the_front_the_trace_and_each_failure_and_the_run_writes_its_sheet(runs):
    outcome, path = runs["optimized"]
    rows = entity_rows(path)
    design = outcome.result["design"]
    assert rows["/placement/front/front_bound"] == len(design["front"]["beacons"]) + 1  # + the series' style row
    assert rows["/placement/trace/trace_bound"] == len(design["trace"]["step"]) + 1
    assert rows["/placement/failures/failed_rmse"] == rows["/placement/failures/failed_bound"] == 4 + 1
    sheet = (path.parent / "install_sheet.csv").read_text().splitlines()
    assert sheet[1].startswith("number,x,y,channel,status,gain") and len(sheet) == 2 + 4
