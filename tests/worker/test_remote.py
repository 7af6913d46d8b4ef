"""``beacon-worker submit`` against the real service (uvicorn in a thread, SQLite): a spec
that names a local survey folder and a local map file has both uploaded first, named by
their content, so a second submission reuses them."""

from __future__ import annotations

import shutil
from pathlib import Path

import httpx
import pytest

from tests.service.helpers import SUBMIT
from tests.worker.helpers import real_service
from worker.client import ServiceClient
from worker.remote import submit_spec, upload_dataset

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "data" / "tetam"


@pytest.fixture
def service(tmp_path):
    with real_service(tmp_path) as (base, _app):
        yield base


def test_a_survey_spec_with_a_local_folder_uploads_it_once(service, tmp_path):
    folder = tmp_path / "office survey"
    folder.mkdir()
    for name in ("points.csv", "transmitters.csv", "map.json"):
        shutil.copy(EXAMPLE / name, folder / name)
    spec = {"kind": "survey", "name": "s", "preset": "smoke", "map": str(folder / "map.json"),
            "survey": {"dataset": str(folder), "split": {"by": "group", "train": ["set_1"], "test": ["set_2"]},
                       "methods": ["knn"]}}
    client = ServiceClient(service, SUBMIT["Authorization"].split()[1], retry_seconds=5)
    try:
        submit_spec(client, Path("s.json"), spec, {}, 0, False, 1.0)
        submit_spec(client, Path("s.json"), spec, {}, 0, False, 1.0)
        again = upload_dataset(client, folder)
    finally:
        client.close()
    datasets = httpx.get(f"{service}/api/v1/datasets", headers=SUBMIT).json()
    assert datasets["total"] == 1 and datasets["items"][0]["name"] == again["name"]
    assert again["name"].startswith("office-survey-")
    runs = httpx.get(f"{service}/api/v1/runs", headers=SUBMIT).json()["items"]
    assert len(runs) == 2
    stored = httpx.get(f"{service}/api/v1/runs/{runs[0]['id']}", headers=SUBMIT).json()
    assert stored["spec"]["survey"]["dataset"] == again["id"]  # the service keeps the id
