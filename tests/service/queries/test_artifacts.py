"""Artifact rows (service.queries.artifacts) on both databases: a put stores or replaces a
run's file (one row per name, noting the attempt and lease it came under), a finished run
keeps only the files of the lease that finished it (and the traceback whatever its lease),
and a run's files are found by name, listed by name and dropped one by one."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from beaconlib import protocol
from service import queries, submission
from service.db import Database
from service.models import Artifact

A, B = "a" * 64, "b" * 64  # two leases' token digests


@pytest.fixture
def runs(db) -> list[int]:
    body = {"spec": {"preset": "smoke"}, "sweep": {"seed": [0, 1]}}
    with db.session() as session:
        made, _ = submission.submit_experiment(session, body=body, idempotency_key=None, max_attempts=3)
        return [run.id for run in made.runs]


def lease(digest: str | None, attempt: int = 1):
    """What ``put`` reads of the job a file came under: its attempt and its lease's digest."""
    return SimpleNamespace(attempts=attempt, lease_token_sha256=digest)


def put(session, run_id: int, name: str, job, sha: str = "c" * 64, size: int = 10) -> Artifact:
    return queries.artifacts.put(session, run_id=run_id, name=name, sha256=sha, size=size,
                                 content_type="application/octet-stream", job=job)


def names(db: Database, run_id: int) -> list[str]:
    with db.session() as session:
        return [a.name for a in queries.artifacts.of_run(session, run_id=run_id)]


def test_a_put_replaces_the_file_of_the_same_name(db, runs):
    run_id = runs[0]
    with db.session() as session:
        first = put(session, run_id, "model.pt", lease(A, attempt=1), sha="1" * 64, size=5)
        first_id = first.id
    with db.session() as session:
        second = put(session, run_id, "model.pt", lease(B, attempt=2), sha="2" * 64, size=7)
        assert second.id == first_id
    with db.session() as session:
        (row,) = session.query(Artifact).filter_by(run_id=run_id).all()
        assert (row.name, row.sha256, row.size, row.attempt, row.lease_sha256) == ("model.pt", "2" * 64, 7, 2, B)
        assert row.content_type == "application/octet-stream" and row.created_at is not None


def test_the_same_name_on_two_runs_is_two_files(db, runs):
    with db.session() as session:
        put(session, runs[0], "result.json", lease(A), sha="1" * 64)
        put(session, runs[1], "result.json", lease(B), sha="2" * 64)
    with db.session() as session:
        assert queries.artifacts.named(session, run_id=runs[0], name="result.json").sha256 == "1" * 64
        assert queries.artifacts.named(session, run_id=runs[1], name="result.json").sha256 == "2" * 64
        assert queries.artifacts.named(session, run_id=runs[0], name="model.pt") is None
        assert queries.artifacts.referenced_digests(session) >= {"1" * 64, "2" * 64}


def test_of_run_lists_a_runs_files_by_name(db, runs):
    with db.session() as session:
        for name in ("zz.txt", "a.json", "m.png", "b.json"):
            put(session, runs[0], name, lease(A))
        put(session, runs[1], "other.txt", lease(A))
    assert names(db, runs[0]) == sorted(["zz.txt", "a.json", "m.png", "b.json"])
    assert names(db, runs[1]) == ["other.txt"]


def test_keep_of_lease_drops_the_files_of_other_leases_but_keeps_the_traceback(db, runs):
    run_id, other = runs
    with db.session() as session:
        put(session, run_id, "result.json", lease(A, attempt=2))
        put(session, run_id, "curve.png", lease(A, attempt=2))
        put(session, run_id, "model.pt", lease(B, attempt=1))  # an earlier, expired holder's
        put(session, run_id, "old.txt", lease(None))  # uploaded before leases were noted
        put(session, run_id, protocol.TRACEBACK_FILE, lease(B, attempt=1))
        put(session, other, "model.pt", lease(B))  # another run's file under lease B
    with db.session() as session:
        queries.artifacts.keep_of_lease(session, run_id=run_id, lease_sha256=A)
    assert names(db, run_id) == sorted(["result.json", "curve.png", protocol.TRACEBACK_FILE])
    assert names(db, other) == ["model.pt"]


def test_drop_removes_one_file_of_one_run(db, runs):
    with db.session() as session:
        put(session, runs[0], "a.txt", lease(A))
        put(session, runs[0], "b.txt", lease(A))
        put(session, runs[1], "a.txt", lease(A))
    with db.session() as session:
        queries.artifacts.drop(session, run_id=runs[0], name="a.txt")
        queries.artifacts.drop(session, run_id=runs[0], name="missing.txt")  # nothing to drop: no error
    assert names(db, runs[0]) == ["b.txt"]
    assert names(db, runs[1]) == ["a.txt"]
