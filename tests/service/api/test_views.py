"""The routers' row-to-model conversions (service.api.views) on both databases: a map's
summary is the same whether it is read whole (MapRow.of) or counted in the database
(queries.maps.page), and a run's summary carries its run's, job's and map's fields, its
dates timezone-aware."""

from __future__ import annotations

from datetime import timedelta

from beaconlib import JobState, from_dict
from service import queries, queue, submission
from service.api.views import map_out, map_summary, run_summary
from service.clock import aware, now
from service.models import MapRecord, Run
from service.queries.maps import MapRow


def test_a_maps_summary_is_the_same_read_whole_or_counted_in_the_database(db):
    with db.session() as session:
        queries.maps.create(session, plan=from_dict({"name": "lab", "width": 2.0, "height": 1.0,
                                                     "sites": {"nx": 3, "ny": 2},
                                                     "walls": [[0, 0.5, 1.5, 0.5], [1, 0, 1, 0.4]]}))
        queries.maps.create(session, plan=from_dict({"name": "bare", "width": 1.0, "height": 1.0, "walls": [],
                                                     "sites": [[0.5, 0.5]]}))
    with db.session() as session:
        rows, total = queries.maps.page(session, limit=50, offset=0)
        records = {r.id: r for r in session.query(MapRecord)}
        assert total == len(rows) == len(records) == 5
        for row in rows:
            whole = map_summary(MapRow.of(records[row.id]))
            assert map_summary(row) == whole
            assert (whole.num_walls, whole.num_sites) == (len(records[row.id].walls), len(records[row.id].sites))
            assert whole.created_at.tzinfo is not None
        by_name = {row.name: map_summary(row) for row in rows}
        assert (by_name["lab"].num_walls, by_name["lab"].num_sites, by_name["lab"].builtin) == (2, 6, False)
        assert (by_name["bare"].num_walls, by_name["bare"].num_sites) == (0, 1)
        assert by_name["map1"].builtin and by_name["map1"].num_walls > 0
        out = map_out(records[rows[-1].id])  # the whole map: its summary with its walls and sites
        assert out.model_dump(exclude={"walls", "sites"}) == map_summary(rows[-1]).model_dump()
        assert len(out.walls) == out.num_walls and len(out.sites) == out.num_sites


def test_a_runs_summary_carries_its_runs_jobs_and_maps_fields(db):
    body = {"spec": {"preset": "smoke", "map": "map2", "channels": 2}, "sweep": {"seed": [3, 4]}}
    with db.session() as session:
        made, _ = submission.submit_experiment(session, body=body, idempotency_key=None, max_attempts=3)
        experiment_id, (first, second) = made.id, [run.id for run in made.runs]
    with db.session() as session:
        claimed = queue.claim(session, worker_id="w", capabilities=[], lease_seconds=60, check_expired=False)
        assert claimed.run_id == first
        queue.heartbeat(session, job_id=claimed.job_id, lease_token=claimed.lease_token, progress=0.25,
                        lease_seconds=60)
        queries.runs.store_result(session, run=session.get(Run, first),
                                  result={"metrics": {"rmse": 0.5, "max_error": 1.5, "num_beacons": 4}})
    with db.session() as session:
        summary = run_summary(*queries.runs.get(session, run_id=first))
        run = session.get(Run, first)
        assert (summary.id, summary.experiment_id, summary.map) == (first, experiment_id, "map2")
        assert (summary.kind, summary.method, summary.propagation) == (run.kind, run.method, run.propagation)
        assert summary.channels == 2 and summary.sweep_point == {"seed": 3}
        assert (summary.state, summary.attempts, summary.progress) == (JobState.RUNNING, 1, 0.25)
        assert (summary.rmse, summary.max_error, summary.num_beacons) == (0.5, 1.5, 4)
        assert summary.created_at.tzinfo is not None
        assert abs(summary.created_at - now()) < timedelta(minutes=5)
        assert summary.created_at == aware(run.created_at)  # the run's, as UTC on both databases
        queued = run_summary(*queries.runs.get(session, run_id=second))
        assert (queued.state, queued.attempts, queued.progress, queued.sweep_point) == (JobState.QUEUED, 0, 0.0,
                                                                                         {"seed": 4})
        assert (queued.rmse, queued.max_error, queued.num_beacons) == (None, None, None)
