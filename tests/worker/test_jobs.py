"""The client commands a user types against a service (real service in a thread on SQLite,
the CLI as a real process): ``submit`` of every example and of a spec file's sweep, map
uploads in each format, paths relative to the spec file, ``cancel``, ``retry``, ``show``,
``download``, ``leaderboard``, ``datasets``, ``runs list`` newest first, Ctrl-C during
``--wait`` and a service that is down."""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.service.helpers import SUBMIT, free_port
from tests.worker.helpers import real_service

pytestmark = pytest.mark.slow  # a real process per command
ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = [p for folder in ("", "studies", "demo") for p in sorted((ROOT / "examples" / folder).glob("*.json"))]
TOKEN = SUBMIT["Authorization"].split()[1]
SVG = (b'<svg xmlns="http://www.w3.org/2000/svg" width="1000" height="700">'
       b'<rect x="0" y="0" width="1000" height="700" fill="none" stroke="black"/>'
       b'<line x1="500" y1="0" x2="500" y2="400" stroke="black"/></svg>')


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    with real_service(tmp_path_factory.mktemp("service")) as (base, _app):
        yield base


def cli(service: str, *args: str, cwd: Path = ROOT, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("BEACON_")}
    env.update(BEACON_API=service, BEACON_TOKEN=TOKEN, BEACON_HOME=str(cwd / ".no-home"), COLUMNS="200")
    return subprocess.run([sys.executable, "-m", "worker", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def runs(service: str, **params) -> list[dict]:
    return httpx.get(f"{service}/api/v1/runs", params={"limit": 500, **params}, headers=SUBMIT).json()["items"]


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: str(p.relative_to(ROOT / "examples")))
def test_submit_accepts_every_example(service, example, tmp_path):
    # from another folder: the examples' own paths are relative to their files
    res = cli(service, "submit", str(example), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    body = json.loads(example.read_text())
    expected = 1
    for values in (body.get("sweep") or {}).values():
        expected *= len(values)
    assert f"{expected} run(s) queued" in res.stdout
    experiment = int(res.stdout.split("experiment ")[1].split(":")[0])
    assert len(runs(service, experiment_id=experiment)) == expected


def test_a_sweep_section_and_sweep_options_add_up_and_bad_points_are_one_line(service, tmp_path):
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({"preset": "smoke", "map": "map1", "sweep": {"seed": [0, 1]}}))
    res = cli(service, "submit", str(spec), "--sweep", "channels=4,8")
    assert res.returncode == 0, res.stderr
    experiment = int(res.stdout.split("experiment ")[1].split(":")[0])
    points = sorted((r["sweep_point"]["seed"], r["sweep_point"]["channels"])
                    for r in runs(service, experiment_id=experiment))
    assert points == [(0, 4), (0, 8), (1, 4), (1, 8)]
    before = len(runs(service))
    bad = cli(service, "submit", str(spec), "--sweep", "channels=0")
    assert bad.returncode == 2 and "sweep point" in bad.stderr and "channels" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and len(runs(service)) == before  # nothing queued


def test_runs_list_is_newest_first_with_map_sweep_point_and_units(service, tmp_path):
    spec = tmp_path / "two.json"
    spec.write_text(json.dumps({"preset": "smoke", "map": "map2", "sweep": {"seed": [5, 6]}}))
    assert cli(service, "submit", str(spec)).returncode == 0
    listed = cli(service, "runs", "list", "--limit", "2")
    assert listed.returncode == 0, listed.stderr
    # piped: one record per line, each whole (a number never cut across lines)
    rows = [line for line in listed.stdout.splitlines() if "map: map2" in line]
    assert len(rows) == 2 and "sweep point: seed=6" in rows[0] and "sweep point: seed=5" in rows[1]  # newest first
    ids = [int(row.split("run: ")[1].split()[0]) for row in rows]
    assert ids[0] > ids[1] and all("state: queued" in row and "beacons: -" in row for row in rows)
    assert listed.stdout.startswith("runs, newest first:") and "lower is better" in listed.stdout


def test_piped_tables_are_one_record_a_line_with_integers_as_integers_and_say_when_empty():
    import io

    from rich.console import Console

    from worker.console import show_table
    from worker.remote import runs_table

    wide = {"id": 7, "map": "a-map-with-a-very-long-name-indeed", "kind": "localization",
            "method": "learned[gumbel-softmax]/learned", "state": "succeeded", "rmse": 0.2270993, "max_error": 0.9,
            "num_beacons": 494.0, "sweep_point": {"seed": 1, "training.iterations": 40000}}
    buffer = io.StringIO()
    console = Console(file=buffer, width=80, force_terminal=False)
    show_table(runs_table("runs", [wide], {}), console)
    lines = buffer.getvalue().splitlines()
    assert lines[0] == "runs:" and len(lines) == 3
    assert "method: learned[gumbel-softmax]/learned" in lines[1] and "RMSE: 0.2271" in lines[1]
    assert "beacons: 494  " in lines[1] + "  " and "494.0000" not in lines[1]
    buffer = io.StringIO()
    show_table(runs_table("runs", [], {}), Console(file=buffer, width=80, force_terminal=False))
    assert "(none)" in buffer.getvalue()


def test_the_runs_table_gives_units_a_surveys_best_method_and_fits_80_columns():
    from rich.console import Console

    from worker.remote import runs_table

    localization = {"id": 12, "map": "map1", "kind": "localization", "method": "learned/learned",
                    "state": "succeeded", "rmse": 0.0749, "max_error": 0.31, "num_beacons": 44, "sweep_point": {}}
    survey = {"id": 13, "map": "tetam-1", "kind": "survey", "method": "survey:knn,mlp", "state": "succeeded",
              "rmse": None, "max_error": None, "num_beacons": None, "sweep_point": {}}
    queued = {**localization, "id": 14, "state": "queued", "rmse": None, "max_error": None, "num_beacons": None}
    console = Console(width=80, record=True)
    console.print(runs_table("runs", [queued, survey, localization],
                             {13: {"knn_rmse": 4.2, "mlp_rmse": 3.9, "fit_n": 2.0}}))
    text = console.export_text()
    assert all(len(line) <= 80 for line in text.splitlines())
    rows = {line.split("│")[1].strip(): line for line in text.splitlines() if line.startswith("│")}
    assert "0.0749" in rows["12"] and " map " in rows["12"] and "44" in rows["12"]
    assert "3.9000" in rows["13"] and " m " in rows["13"] and "mlp" in text  # the best method's RMSE, metres
    assert "sweep point" not in text  # no run has one
    assert "map: map units" in text and "m: metres" in text and "lower is better" in text


def test_maps_upload_takes_the_services_formats(service, tmp_path):
    svg = tmp_path / "office.svg"
    svg.write_bytes(SVG)
    res = cli(service, "maps", "upload", str(svg))
    assert res.returncode == 0, res.stderr
    assert "office-" in res.stdout and "walls" in res.stdout
    blocked = np.zeros((70, 100), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    picture = tmp_path / "mask.png"
    buffer = io.BytesIO()
    Image.fromarray(np.where(blocked, 0, 255).astype(np.uint8)).save(buffer, format="PNG")
    picture.write_bytes(buffer.getvalue())
    unscaled = cli(service, "maps", "upload", str(picture))
    assert unscaled.returncode == 2 and "scale" in unscaled.stderr and len(unscaled.stderr.strip().splitlines()) == 1
    scaled = cli(service, "maps", "upload", str(picture), "--scale", "0.01", "--name", "mask")
    assert scaled.returncode == 0, scaled.stderr
    stored = httpx.get(f"{service}/api/v1/maps/mask", headers=SUBMIT).json()
    assert stored["width"] == pytest.approx(1.0, abs=0.02)
    odd = tmp_path / "plan.bin"
    odd.write_bytes(SVG)
    unknown = cli(service, "maps", "upload", str(odd))
    assert unknown.returncode == 2 and "--format" in unknown.stderr
    forced = cli(service, "maps", "upload", str(odd), "--format", "svg", "--name", "forced")
    assert forced.returncode == 0, forced.stderr


def test_paths_in_a_spec_are_relative_to_its_file_and_a_missing_map_is_a_missing_file(service, tmp_path):
    folder = tmp_path / "project"
    (folder / "plans").mkdir(parents=True)
    shutil.copy(ROOT / "beaconlib" / "data" / "map1.txt", folder / "plans" / "office.txt")
    spec = folder / "spec.json"
    spec.write_text(json.dumps({"preset": "smoke", "map": "plans/office.txt"}))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = cli(service, "submit", str(spec), cwd=elsewhere)
    assert res.returncode == 0, res.stderr
    assert "uploaded map" in res.stderr and "office-" in res.stderr
    spec.write_text(json.dumps({"preset": "smoke", "map": "plans/nowhere.txt"}))
    missing = cli(service, "submit", str(spec), cwd=elsewhere)
    assert missing.returncode == 2 and "no such map file" in missing.stderr and "nowhere.txt" in missing.stderr
    local = cli(service, "run", str(spec), cwd=elsewhere)
    assert local.returncode == 2 and "no such map file" in local.stderr


def test_cancel_retry_show_and_download(service, tmp_path):
    spec = tmp_path / "one.json"
    spec.write_text(json.dumps({"name": "to-cancel", "preset": "smoke", "map": "map3"}))
    assert cli(service, "submit", str(spec)).returncode == 0
    [run] = [r for r in runs(service) if r["map"] == "map3" and r["state"] == "queued"]
    rid = str(run["id"])
    cancelled = cli(service, "cancel", rid)
    assert cancelled.returncode == 0 and f"run {rid}: cancelled" in cancelled.stdout
    again = cli(service, "cancel", rid)
    assert again.returncode == 2 and "already cancelled" in again.stderr
    retried = cli(service, "retry", rid)
    assert retried.returncode == 0 and "queued again" in retried.stdout
    shown = cli(service, "show", rid)
    assert shown.returncode == 0 and "to-cancel" in shown.stdout and "queued" in shown.stdout
    assert "smoke" in shown.stdout
    nothing = cli(service, "download", rid, "-o", str(tmp_path))
    assert nothing.returncode == 2 and "has no file 'result.json'" in nothing.stderr
    experiment = str(run["experiment_id"])
    whole = cli(service, "cancel", "--experiment", experiment)
    assert whole.returncode == 0, whole.stderr
    assert httpx.get(f"{service}/api/v1/runs/{rid}", headers=SUBMIT).json()["state"] == "cancelled"
    unknown = cli(service, "show", "99999")
    assert unknown.returncode == 2 and "run 99999" in unknown.stderr


def test_leaderboard_and_datasets(service):
    board = cli(service, "leaderboard", "--map", "map1")
    assert board.returncode == 0, board.stderr
    assert "lower is better" in board.stdout
    before = cli(service, "datasets", "list")
    assert before.returncode == 0 and ("no datasets yet" in before.stdout) != ("transmitters" in before.stdout)
    uploaded = cli(service, "datasets", "upload", str(ROOT / "examples" / "data" / "tetam"))
    assert uploaded.returncode == 0, uploaded.stderr
    listed = cli(service, "datasets", "list")
    assert listed.returncode == 0 and "tetam-" in listed.stdout and "transmitters" in listed.stdout
    missing = cli(service, "datasets", "upload", str(ROOT / "examples"))
    assert missing.returncode == 2 and "points.csv" in missing.stderr


def test_ctrl_c_while_waiting_says_the_job_goes_on_and_how_to_cancel_it(service, tmp_path):
    spec = tmp_path / "wait.json"
    spec.write_text(json.dumps({"preset": "smoke", "map": "map1", "name": "waited"}))
    env = {k: v for k, v in os.environ.items() if not k.startswith("BEACON_")}
    env.update(BEACON_API=service, BEACON_TOKEN=TOKEN, BEACON_HOME=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "worker", "submit", str(spec), "--wait", "--poll", "0.2"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        queued = proc.stdout.readline()  # printed once the service took it: the wait has begun
        assert "run(s) queued" in queued
        experiment = queued.split("experiment ")[1].split(":")[0]
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    assert f"experiment {experiment} goes on" in stderr and f"beacon-worker cancel --experiment {experiment}" in stderr
    assert "Traceback" not in stderr
    [run] = runs(service, experiment_id=int(experiment))
    assert run["state"] == "queued"  # it does go on


def test_a_service_that_is_down_is_reported_at_once_with_the_command_that_starts_one(tmp_path):
    nobody = f"http://127.0.0.1:{free_port()}"
    for args in (["runs", "list"], ["submit", str(ROOT / "examples" / "learned_map1.json")], ["show", "1"]):
        res = cli(nobody, *args, cwd=tmp_path, timeout=30)
        assert res.returncode == 1, res.stderr
        [line] = res.stderr.strip().splitlines()
        assert "no Beacon Lab service answers" in line and "beacon-lab up" in line


def test_show_says_how_far_from_chance_and_the_install_sheet_is_saved(service, tmp_path):
    from beaconlib import clean, parse_spec, run_experiment
    from tests.service.helpers import WORKER

    spec = {"name": "placed", "preset": "smoke", "map": "map1", "channels": 4, "evaluation": {"failure_draws": 1},
            "placement": {"kind": "optimized", "count": 5},
            "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.02}}}
    # the highest priority: claimed before what earlier tests left queued
    rid = httpx.post(f"{service}/api/v1/experiments", json={"spec": spec, "priority": 100},
                     headers=SUBMIT).json()["runs"][0]["id"]
    job = httpx.post(f"{service}/api/v1/worker/claim", json={"worker_id": "w1", "capabilities": []},
                     headers=WORKER).json()
    assert job["spec"]["name"] == "placed"
    result = clean(run_experiment(parse_spec(job["spec"])))
    done = httpx.post(
        f"{service}/api/v1/worker/jobs/{job['job_id']}/complete",
        json={"worker_id": "w1", "result": result},
        headers={**WORKER, "X-Lease-Token": job["lease_token"]},
    )
    assert done.status_code == 204, done.text
    shown = cli(service, "show", str(rid))
    assert shown.returncode == 0, shown.stderr
    assert "always answering the centre" in shown.stdout and "one fails" in shown.stdout
    assert f"runs install-sheet {rid}" in shown.stdout
    png, csv_file = tmp_path / "sheet.png", tmp_path / "sheet.csv"
    assert cli(service, "runs", "install-sheet", str(rid), "-o", str(png)).returncode == 0
    assert Image.open(png).size[0] > 300
    assert cli(service, "runs", "install-sheet", str(rid), "-o", str(csv_file)).returncode == 0
    assert len(csv_file.read_text().splitlines()) == 2 + 5
    wrong = cli(service, "runs", "install-sheet", str(rid), "-o", str(tmp_path / "sheet.txt"))
    assert wrong.returncode == 2 and "a .csv or a .png" in wrong.stderr
