"""Finding 9 (the service's part): overwritten artifacts leave no orphaned blobs."""

from __future__ import annotations

import time

from tests.security.helpers import claim, submit, upload
from tests.service.helpers import ADMIN


def blobs(store_root) -> set[str]:
    return {p.name for p in store_root.glob("*/*") if len(p.name) == 64}


def test_overwritten_checkpoints_leave_only_referenced_blobs(database_url, tmp_path):
    from tests.security.conftest import make_client

    with make_client(database_url, tmp_path, artifact_gc_seconds=0.2, artifact_gc_grace_seconds=0.5,
                     expiry_check_seconds=0.05) as client:
        submit(client)
        job = claim(client)
        for i in range(6):
            assert upload(client, job, "checkpoint.pt", f"weights {i}".encode()).status_code == 201
        assert upload(client, job, "result.json", b"{}").status_code == 201
        listed = {a["sha256"] for a in client.get(f"/api/v1/runs/{job['run_id']}/artifacts", headers=ADMIN).json()}
        assert len(listed) == 2
        root = client.app.state.store.root
        deadline = time.monotonic() + 30
        while blobs(root) != listed and time.monotonic() < deadline:
            time.sleep(0.05)  # the service's maintenance task collects on its own schedule
        assert blobs(root) == listed
        assert (
            client.get(f"/api/v1/runs/{job['run_id']}/artifacts/checkpoint.pt", headers=ADMIN).content == b"weights 5"
        )


def test_a_young_unreferenced_blob_survives_the_grace_period(tmp_path):
    from service.artifacts import ArtifactStore

    store = ArtifactStore(tmp_path / "store")
    sha, _ = store.save_bytes(b"an upload whose row is not written yet")
    assert store.collect(set, grace_seconds=600) == 0 and store.path(sha).exists()
    assert store.collect(lambda: {sha}, grace_seconds=0) == 0 and store.path(sha).exists()
    assert store.collect(set, grace_seconds=0) == 1 and not store.path(sha).exists()
