"""The application's own duties (``service.app``), apart from its routes: the built-in maps
stored at start-up, once however often it starts; the collector of artifact bytes that takes
only what no row references (a run's file, a dataset's) and only past its grace; the API's
router under the protocol's prefix. Each on SQLite and PostgreSQL."""

from __future__ import annotations

from beaconlib import BUILTIN_MAPS, protocol
from service import queries
from service.app import collect_artifacts
from tests.service.conftest import make_client
from tests.service.helpers import SUBMIT


def test_the_built_in_maps_are_stored_once_however_often_it_starts(migrated_url, tmp_path):
    for _ in range(2):
        with make_client(migrated_url, tmp_path) as client:
            listed = client.get(f"{protocol.API_BASE}/maps", headers=SUBMIT).json()
    builtin = [m["name"] for m in listed["items"] if m["builtin"]]
    assert sorted(builtin) == sorted(BUILTIN_MAPS)


def test_the_collector_takes_only_unreferenced_bytes_past_their_grace(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        app = client.app
        store, db = app.state.store, app.state.db
        kept, _ = store.save_bytes(b"a run's file")
        orphan, _ = store.save_bytes(b"an overwritten checkpoint")
        run_id = client.post(f"{protocol.API_BASE}/experiments", headers=SUBMIT,
                             json={"spec": {"preset": "smoke"}}).json()["runs"][0]["id"]
        with db.session() as session:
            _run, job, _ = queries.runs.get(session, run_id=run_id)
            queries.artifacts.put(session, run_id=run_id, name="notes.txt", sha256=kept, size=12,
                                  content_type="text/plain", job=job)
        assert collect_artifacts(db, store, grace_seconds=3600) == 0  # within the grace: nothing taken
        assert store.path(orphan).is_file()
        assert collect_artifacts(db, store, grace_seconds=0) == 1
        assert not store.path(orphan).exists() and store.path(kept).is_file()
