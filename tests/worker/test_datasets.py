"""A served survey job's dataset, downloaded by the worker from the real service (uvicorn in
a thread, SQLite) under the job's lease, and read back as the survey that was uploaded."""

from __future__ import annotations

from typing import get_args

import httpx
import numpy as np
import pytest
from starlette.applications import Starlette
from starlette.responses import Response
from starlette.routing import Route

from beaconlib import ExperimentSpec, parse_spec, read_survey
from service.models import Run
from tests.service.helpers import SMOKE, SUBMIT
from tests.worker.fake_service import serving
from tests.worker.helpers import real_service
from worker.client import ClientError, Lease, LeaseGone, ServiceClient
from worker.datasets import load_job_survey, survey_dataset_id

TRANSMITTERS = "id,x,y\nap1,0,0\nap2,10,0\n"
POINTS = "x,y,group,ap1,ap2\n1,1,day1,-40,\n9,1,day2,-72,-41\n"
SURVEY_KIND = "survey" in get_args(ExperimentSpec.model_fields["kind"].annotation)


@pytest.fixture
def service(tmp_path):
    """(base URL, the app) of a real service on a migrated SQLite file, with one dataset."""
    with real_service(tmp_path) as (base, app):
        res = httpx.post(f"{base}/api/v1/datasets", params={"name": "office"}, headers=SUBMIT,
                         files={"points": ("p.csv", POINTS), "transmitters": ("t.csv", TRANSMITTERS)})
        assert res.status_code == 201, res.text
        yield base, app


@pytest.fixture
def worker_client(service):
    client = ServiceClient(service[0], "wrk-token", retry_seconds=5)
    yield client
    client.close()


def held_job(service, worker_client, dataset_id: int) -> Lease:
    """A claimed job whose run's stored spec names the dataset (as a submitted survey's does)."""
    base, app = service
    assert httpx.post(f"{base}/api/v1/experiments", json={"spec": SMOKE}, headers=SUBMIT).status_code == 201
    job = worker_client.claim("w1", [])
    with app.state.db.session() as session:
        run = session.get(Run, job.run_id)
        run.spec = {**run.spec, "kind": "survey", "survey": {"dataset": dataset_id}}
    return Lease.of(job, "w1")


def test_the_job_survey_is_the_uploaded_one(service, worker_client, tmp_path):
    lease = held_job(service, worker_client, 1)
    survey = load_job_survey(worker_client, lease, {"kind": "survey", "survey": {"dataset": 1}})
    (tmp_path / "p.csv").write_text(POINTS)
    (tmp_path / "t.csv").write_text(TRANSMITTERS)
    uploaded = read_survey(tmp_path / "p.csv", tmp_path / "t.csv")
    assert survey.transmitters == uploaded.transmitters and survey.group.tolist() == ["day1", "day2"]
    assert np.array_equal(survey.xy, uploaded.xy) and np.array_equal(survey.rssi, uploaded.rssi, equal_nan=True)


def test_files_land_in_the_folder_given(service, worker_client, tmp_path):
    lease = held_job(service, worker_client, 1)
    points, transmitters = worker_client.dataset_files(lease, 1, tmp_path / "d")
    assert (points, transmitters) == (tmp_path / "d" / "points.csv", tmp_path / "d" / "transmitters.csv")
    assert transmitters.read_text() == "id,x,y\nap1,0.0,0.0\nap2,10.0,0.0\n"


def test_no_stored_dataset_no_download(worker_client):
    lease = Lease(job_id=1, token="never-used", worker_id="w1")
    for spec in ({"kind": "localization"}, {"kind": "survey", "survey": {"dataset": "data/office"}},
                 {"kind": "survey", "survey": {"dataset": True}}, parse_spec({"preset": "smoke"})):
        assert survey_dataset_id(spec) is None
        assert load_job_survey(worker_client, lease, spec) is None


def test_a_lost_lease_or_another_dataset_is_refused(service, worker_client, tmp_path):
    lease = held_job(service, worker_client, 1)
    stale = Lease(job_id=lease.job_id, token="stale", worker_id="w1")
    with pytest.raises(LeaseGone):
        worker_client.dataset_files(stale, 1, tmp_path)
    with pytest.raises(ClientError, match="404"):
        worker_client.dataset_files(lease, 2, tmp_path)


def test_a_file_that_does_not_match_its_checksum_is_refused(tmp_path):
    async def answer(request):
        return Response(b"id,x,y\n", headers={"X-Checksum-Sha256": "0" * 64})

    app = Starlette(routes=[Route("/api/v1/worker/jobs/{job_id:int}/datasets/{d:int}/files/{name}", answer)])
    with serving(app) as base:
        client = ServiceClient(base, "wrk-token", retry_seconds=5)
        try:
            with pytest.raises(ClientError, match="checksum"):
                client.dataset_files(Lease(job_id=1, token="t", worker_id="w1"), 3, tmp_path)
        finally:
            client.close()


@pytest.mark.skipif(not SURVEY_KIND, reason="the survey spec kind has not landed in beaconlib.specs yet")
def test_a_submitted_survey_spec_gives_the_worker_its_dataset(service, worker_client):
    base, _ = service
    spec = {"kind": "survey", "preset": "smoke", "name": "s", "map": "map1",
            "survey": {"dataset": "office", "split": {"by": "group", "train": ["day1"], "test": ["day2"]},
                       "methods": ["knn"]}}
    assert httpx.post(f"{base}/api/v1/experiments", json={"spec": spec}, headers=SUBMIT).status_code == 201
    job = worker_client.claim("w1", [])
    survey = load_job_survey(worker_client, Lease.of(job, "w1"), parse_spec(job.spec))
    assert survey is not None and len(survey) == 2 and survey.transmitters == ["ap1", "ap2"]


def test_the_dataset_of_a_fitted_propagation_is_the_jobs_too():
    assert survey_dataset_id({"kind": "localization", "propagation": {"fit": {"dataset": 4}}}) == 4
    assert survey_dataset_id({"propagation": {"fit": {"dataset": 4}}}) == 4  # localization is the default kind
    assert survey_dataset_id({"kind": "localization", "propagation": {"fit": {"dataset": "plans/office"}}}) is None
    assert survey_dataset_id({"kind": "network-localization", "propagation": {"fit": {"dataset": 4}}}) is None
