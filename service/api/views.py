"""Row -> response model conversions shared by the routers."""

from service.clock import aware
from service.models import Artifact, Job, MapRecord, Run
from service.queries.maps import MapRow
from service.schemas import ArtifactOut, MapOut, MapSummary, RunOut, RunSummary
from service.text import first_line


def artifact_out(a: Artifact) -> ArtifactOut:
    return ArtifactOut(name=a.name, size=a.size, sha256=a.sha256, content_type=a.content_type,
                       created_at=aware(a.created_at), attempt=a.attempt)


def map_summary(r: MapRow) -> MapSummary:
    return MapSummary(id=r.id, name=r.name, width=r.width, height=r.height, num_walls=r.walls,
                      num_sites=r.sites, builtin=r.builtin, created_at=aware(r.created_at))


def map_out(r: MapRecord) -> MapOut:
    return MapOut(**map_summary(MapRow.of(r)).model_dump(), walls=r.walls, sites=r.sites)


def run_summary(run: Run, job: Job, map_name: str) -> RunSummary:
    return RunSummary(
        id=run.id, experiment_id=run.experiment_id, map=map_name, kind=run.kind, method=run.method,
        propagation=run.propagation, channels=run.channels, state=job.state, attempts=job.attempts,
        progress=job.progress, rmse=run.rmse, max_error=run.max_error, num_beacons=run.num_beacons,
        sweep_point=run.sweep_point, created_at=aware(run.created_at),
    )


def run_out(run: Run, job: Job, map_name: str, *, show_worker: bool) -> RunOut:
    return RunOut(
        **run_summary(run, job, map_name).model_dump(), spec=run.spec, metrics=run.metrics,
        worker=job.lease_owner if show_worker else None, error=first_line(job.error),
        cancel_requested=job.cancel_requested,
        started_at=aware(job.started_at), finished_at=aware(job.finished_at),
        lease_expires_at=aware(job.lease_expires_at),
    )
