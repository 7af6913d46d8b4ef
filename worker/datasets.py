"""A served survey job's dataset: the spec names a stored dataset by id (the service
resolved any name at submit), the worker downloads its two files under the job's lease and
reads them with ``read_survey``; the survey is then passed to the run (``run_spec(...,
survey=...)``), since a dataset id is nothing a local run could open."""

from __future__ import annotations

import tempfile
from pathlib import Path

from beaconlib import ExperimentSpec, Survey, read_survey
from worker.client import Lease, ServiceClient


def survey_dataset_id(spec: ExperimentSpec | dict) -> int | None:
    """The stored dataset id a ``survey`` spec names; None for any other spec, or a survey
    that names a path (a local run's)."""
    data = spec.model_dump(mode="json") if isinstance(spec, ExperimentSpec) else spec
    if not isinstance(data, dict) or data.get("kind") != "survey":
        return None
    ref = (data.get("survey") or {}).get("dataset")
    return ref if type(ref) is int else None


def load_job_survey(client: ServiceClient, lease: Lease, spec: ExperimentSpec | dict) -> Survey | None:
    """The survey of the held job's dataset (downloaded to a temporary folder, removed
    after reading), or None when ``spec`` names no stored dataset. A file that does not read
    is the reader's ``BeaconLabError``; a failed download the client's ``ServiceError``."""
    dataset_id = survey_dataset_id(spec)
    if dataset_id is None:
        return None
    with tempfile.TemporaryDirectory(prefix=f"beacon-dataset-{dataset_id}-") as folder:
        points, transmitters = client.dataset_files(lease, dataset_id, Path(folder))
        return read_survey(points, transmitters)
