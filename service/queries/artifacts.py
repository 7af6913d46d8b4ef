"""A run's files as rows (name, digest, size, the attempt and lease they came under); the
bytes are ``service.artifacts.ArtifactStore``'s."""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from beaconlib import protocol
from service.clock import now
from service.models import Artifact, Job
from service.queries import datasets


def referenced_digests(session: Session) -> set[str]:
    return set(session.scalars(select(Artifact.sha256).distinct())) | datasets.dataset_digests(session)


def named(session: Session, *, run_id: int, name: str) -> Artifact | None:
    return session.scalar(select(Artifact).where(Artifact.run_id == run_id, Artifact.name == name))


def of_run(session: Session, *, run_id: int) -> list[Artifact]:
    return list(session.scalars(select(Artifact).where(Artifact.run_id == run_id).order_by(Artifact.name)))


def put(session: Session, *, run_id: int, name: str, sha256: str, size: int, content_type: str,
                 job: Job) -> Artifact:
    """Store or replace a run's file, noting the attempt and the lease it came under."""
    existing = named(session, run_id=run_id, name=name)
    if existing is None:
        existing = Artifact(run_id=run_id, name=name, created_at=now())
        session.add(existing)
    existing.sha256, existing.size, existing.content_type, existing.created_at = sha256, size, content_type, now()
    existing.attempt, existing.lease_sha256 = job.attempts, job.lease_token_sha256
    session.flush()
    return existing


def keep_of_lease(session: Session, *, run_id: int, lease_sha256: str) -> None:
    """A finished run shows the files of the lease that finished it: an earlier holder's
    uploads (a released or expired attempt) go, and their bytes are collected later."""
    session.execute(delete(Artifact).where(Artifact.run_id == run_id, Artifact.name != protocol.TRACEBACK_FILE,
                                           (Artifact.lease_sha256 != lease_sha256) | Artifact.lease_sha256.is_(None)))


def drop(session: Session, *, run_id: int, name: str) -> None:
    session.execute(delete(Artifact).where(Artifact.run_id == run_id, Artifact.name == name))
