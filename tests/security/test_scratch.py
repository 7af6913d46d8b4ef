"""Finding 8 of the uploads review, its scratch part: a service stopped mid-upload left its
scratch folder (95 MB) behind. Uploads now unpack under ``<artifact_dir>/.scratch/<host>-
<pid>-*``, removed at shutdown, and a start-up removes the folders of this host's processes
that are gone."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import httpx
import pytest

from service.survey_files import prepare_scratch
from tests.service.conftest import make_client
from tests.service.helpers import SUBMIT, running_service

pytestmark = pytest.mark.slow  # a real service process per test (docs/testing.md)


def test_shutdown_removes_what_uploads_in_flight_left(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        scratch = client.app.state.scratch
        assert scratch.parent == tmp_path / "artifacts" / ".scratch"
        (scratch / "beacon-dataset-x").mkdir()
        (scratch / "beacon-dataset-x" / "points.csv").write_text("x,y\n")
    assert not scratch.exists()


def test_start_up_removes_only_the_folders_of_processes_that_are_gone(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        base = tmp_path / ".scratch"
        host = socket.gethostname()
        folders = {name: base / name for name in (f"{host}-{gone.pid}-abc", f"{host}-{alive.pid}-abc",
                                                  f"other-host-{gone.pid}-abc")}
        for folder in folders.values():
            (folder / "beacon-dataset-1").mkdir(parents=True)
        mine = prepare_scratch(base)
        assert mine.is_dir() and mine.name.startswith(f"{host}-{os.getpid()}-")
        assert {p.name for p in base.iterdir()} == {mine.name, f"{host}-{alive.pid}-abc", f"other-host-{gone.pid}-abc"}
    finally:
        alive.kill()


def big_survey(rows: int = 80_000, transmitters: int = 9) -> tuple[bytes, bytes]:
    ids = [f"t{i}" for i in range(transmitters)]
    tx = ("id,x,y\n" + "".join(f"{t},{i},0\n" for i, t in enumerate(ids))).encode()
    row = ",".join(f"-{50 + i}" for i in range(transmitters))
    points = ("x,y," + ",".join(ids) + "\n" + "".join(f"{i % 97},{i % 89},{row}\n" for i in range(rows))).encode()
    return points, tx


def test_a_service_killed_mid_upload_leaves_nothing_once_started_again(tmp_path):
    url_db, artifacts = f"sqlite:///{tmp_path / 'beacon.db'}", tmp_path / "artifacts"
    points, tx = big_survey()
    with running_service(url_db, artifacts) as (url, proc):
        uploading = threading.Thread(target=lambda: _post(url, points, tx), daemon=True)
        uploading.start()
        deadline = time.monotonic() + 120
        while not list((artifacts / ".scratch").glob("*/beacon-dataset-*/transmitters.csv")):
            assert time.monotonic() < deadline and uploading.is_alive(), "the upload never reached its reader"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)  # mid-parse: both files copied, the survey being read
        proc.wait(30)
        left = list((artifacts / ".scratch").glob("*/beacon-dataset-*"))
        assert left, "the kill came after the upload finished"
    with running_service(url_db, artifacts) as (url, _proc):
        assert not list((artifacts / ".scratch").glob("*/beacon-dataset-*"))
        assert not any(folder.exists() for folder in left)
        assert httpx.get(url + "/api/v1/datasets", headers=SUBMIT, timeout=10).json()["total"] == 0


def _post(url: str, points: bytes, tx: bytes) -> None:
    try:
        httpx.post(url + "/api/v1/datasets", params={"name": "big"}, headers=SUBMIT, timeout=300,
                   files={"points": ("p.csv", points), "transmitters": ("t.csv", tx)})
    except httpx.HTTPError:
        pass  # the server was killed under it
