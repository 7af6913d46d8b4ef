"""A served survey job's dataset: the spec names a stored dataset by id (the service
resolved any name at submit), the worker downloads its two files under the job's lease and
reads them with ``read_survey``; the survey is then passed to the run (``run_spec(...,
survey=...)``), since a dataset id is nothing a local run could open."""

from __future__ import annotations

import tempfile
from pathlib import Path

from beaconlib import ExperimentSpec, Survey, dataset_ref, read_survey
from worker.client import Lease, ServiceClient


def survey_dataset_id(spec: ExperimentSpec | dict) -> int | None:
    """The stored dataset id a spec names (a survey's ``survey.dataset``, a localization's
    ``propagation.fit.dataset``); None for a spec that names none, or a path (a local run's)."""
    ref = dataset_ref(spec.model_dump(mode="json") if isinstance(spec, ExperimentSpec) else spec)
    return ref if type(ref) is int else None


def load_job_survey(client: ServiceClient, lease: Lease, spec: ExperimentSpec | dict) -> Survey | None:
    """The survey of the held job's dataset (downloaded to a temporary folder, removed
    after reading), or None when ``spec`` names no stored dataset. A file that does not read
    is the reader's ``BeaconLabError``; a failed download the client's ``ClientError``."""
    dataset_id = survey_dataset_id(spec)
    if dataset_id is None:
        return None
    with tempfile.TemporaryDirectory(prefix=f"beacon-dataset-{dataset_id}-") as folder:
        points, transmitters = client.dataset_files(lease, dataset_id, Path(folder))
        return read_survey(points, transmitters)
