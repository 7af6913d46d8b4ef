"""The hot queries read an index in order instead of sorting every match: run listings
ordered by a metric and the queue's claim; the leaderboard and the experiments page's
filters read indexes alone, never a run's row (with its JSON columns) on SQLite, which keeps
those columns in the row. Query plans on both databases, over a few thousand runs (at that
size PostgreSQL, whose rows hold their large JSON out of line, rightly scans its small
table; its plans at 100,000 runs are benchmarks/page_latency.py's)."""

import random
from datetime import UTC, datetime

import pytest
from sqlalchemy import event, func, insert, select, update

from service import leaderboard, queries, queue
from service.db import Database
from service.migrate import upgrade
from service.models import Experiment, Job, Run

RUNS = 3000


def populate(database_url: str) -> Database:
    upgrade(database_url)
    db = Database(database_url)
    rng, now = random.Random(0), datetime.now(UTC)
    with db.session() as s:
        s.execute(insert(Experiment), [{"id": 1, "name": "bulk", "submitted": {}, "spec": {}, "priority": 0,
                                        "body_sha256": "0", "created_at": now}])
        runs, jobs = [], []
        for i in range(1, RUNS + 1):
            state = rng.choice(["succeeded"] * 7 + ["failed", "queued", "cancelled"])
            rmse = rng.uniform(0.03, 0.3) if state == "succeeded" else None
            runs.append({"id": i, "experiment_id": 1, "map_id": rng.choice([1, 2, 3]), "sweep_point": {}, "spec": {},
                         "kind": "localization", "method": "learned/learned", "propagation": "standard",
                         "channels": 8, "seed": i % 10, "training_preset": "quick", "protocol": "p", "rmse": rmse,
                         "num_beacons": 20, "config_key": "c", "created_at": now})
            jobs.append({"id": i, "run_id": i, "state": state, "priority": 0, "attempts": 1, "max_attempts": 3,
                         "cancel_requested": False, "progress": 1.0, "created_at": now})
        s.execute(insert(Run), runs)
        s.execute(insert(Job), jobs)
    if db.engine.dialect.name == "postgresql":
        with db.engine.begin() as conn:
            conn.exec_driver_sql("ANALYZE")  # autovacuum's part
    db.refresh_statistics()  # the service's part on SQLite
    return db


@pytest.fixture
def populated(database_url):
    db = populate(database_url)
    yield db
    db.dispose()


def plans_of(db: Database, work, prefix: str) -> list[str]:
    """The plans of the statements starting with ``prefix`` that ``work(session)`` runs."""
    statements = []

    @event.listens_for(db.engine, "before_cursor_execute")
    def keep(conn, cursor, statement, parameters, context, executemany):
        if statement.lstrip().startswith(prefix):
            statements.append((statement, parameters))

    with db.session() as s:
        work(s)
    event.remove(db.engine, "before_cursor_execute", keep)
    postgres = db.engine.dialect.name == "postgresql"
    plans = []
    with db.engine.connect() as conn:
        for statement, parameters in statements:
            explain = ("EXPLAIN " if postgres else "EXPLAIN QUERY PLAN ") + statement
            plans.append("\n".join(str(r[-1]) for r in conn.exec_driver_sql(explain, parameters)))
    return plans


def sorts(plan: str) -> bool:
    """SQLite: a temporary B-tree for ORDER BY; PostgreSQL: a Sort node."""
    return "TEMP B-TREE" in plan or any(line.strip().lstrip("->").strip().startswith("Sort")
                                        for line in plan.splitlines())


def listing_plans(db: Database, **filters) -> tuple[list, list[str]]:
    found = {}

    def listing(s):
        found["rows"] = queries.runs.page(s, filters=filters, order_by="metrics.rmse", limit=50, offset=0)[0]

    plans = plans_of(db, listing, "SELECT runs.id")
    return found["rows"], plans


def test_a_first_page_by_rmse_walks_the_index(populated):
    for filters in ({"map": "map1", "state": "succeeded"}, {}):
        rows, plans = listing_plans(populated, **filters)
        rmses = [run.rmse for run, _job, _map in rows]
        assert len(rows) == 50 and rmses == sorted(rmses) and None not in rmses
        assert len(plans) == 1, plans  # a full page of measured runs: one query
        assert not sorts(plans[0]), plans[0]
        assert "ix_runs_map_rmse" in plans[0] or "ix_runs_rmse" in plans[0], plans[0]


def test_a_claim_reads_the_first_queued_job_off_the_index(populated):
    with populated.session() as s:  # a queue of a thousand, two priorities
        s.execute(update(Job).where(Job.id <= 1000).values(state="queued", priority=Job.id % 2))
    claimed = []
    plans = plans_of(populated, lambda s: claimed.append(
        queue.claim(s, worker_id="w", capabilities=[], lease_seconds=60, check_expired=False)), "UPDATE jobs")
    assert claimed[0].job_id == 1  # the lowest id of the higher priority
    assert len(plans) == 1 and "ix_jobs_claim" in plans[0] and not sorts(plans[0]), plans


def test_the_service_refreshes_sqlite_statistics_at_start(tmp_path):
    from tests.service.conftest import make_client

    url = f"sqlite:///{tmp_path / 'stats.db'}"  # PostgreSQL's are autovacuum's
    db = populate(url)
    with db.engine.begin() as conn:
        conn.exec_driver_sql("DELETE FROM sqlite_stat1")
    with make_client(url, tmp_path) as client:
        assert client.get("/healthz").status_code == 200
    with db.engine.connect() as conn:
        tables = {r[0] for r in conn.exec_driver_sql("SELECT tbl FROM sqlite_stat1")}
    db.dispose()
    assert {"runs", "jobs"} <= tables


def reads_run_rows(plan: str) -> bool:
    """A SQLite plan that reads the runs table itself, not only an index of it: a scan or
    search of ``runs`` without a covering index. Rows looked up one by one by their id are
    allowed (the best run of a group; the runs of the jobs in a state), and so is the one row
    of an experiment's best run found by its (experiment, rmse) (its chance reference)."""
    return any(line.strip().startswith(("SCAN runs", "SEARCH runs")) and "COVERING INDEX" not in line
               and "rowid=?" not in line and "(experiment_id=? AND rmse=?)" not in line for line in plan.splitlines())


def test_the_leaderboard_groups_off_its_index(populated):
    found = {}

    def board(s):
        found["rows"] = leaderboard.leaderboard(s, map_ref=None, propagation=None, channels=None)

    plans = plans_of(populated, board, "SELECT")
    with populated.session() as s:
        succeeded = dict(s.execute(select(Run.map_id, func.count()).join(Job, Job.run_id == Run.id)
                                   .where(Job.state == "succeeded").group_by(Run.map_id)).all())
    assert [(r[0], r[7], r[8]) for r in found["rows"]] == [(f"map{m}", succeeded[m], 10) for m in (1, 2, 3)]
    assert "ix_runs_leaderboard_best" in "".join(plans), plans  # each group's best run: one index walk
    if populated.engine.dialect.name == "sqlite":
        assert "ix_runs_leaderboard" in plans[0] and not any(reads_run_rows(p) for p in plans), plans


@pytest.mark.parametrize(
    ("filters", "matches"),
    [
        ({"map_id": 2}, 1),
        ({"kind": "localization"}, 1),
        ({"state": "succeeded"}, 1),
        ({"state": "queued", "map_id": 1}, 1),
        # fewer matching runs than experiments: those runs are listed instead
        ({"kind": "survey"}, 1),
        ({"state": "running"}, 0),
        ({"kind": "survey", "map_id": 4}, 0),
    ],
)
def test_the_experiments_filters_read_indexes(populated, filters, matches):
    with populated.session() as s:
        s.execute(update(Run).where(Run.id == 7).values(kind="survey"))
    found = {}

    def page(s):
        found["page"] = queries.experiments.page(s, **{"state": None, "map_id": None, "kind": None, "text": None,
                                                  **filters}, limit=25, offset=0)

    plans = plans_of(populated, page, "SELECT")
    rows, total = found["page"]
    assert total == matches and [r.id for r in rows] == [1] * matches
    if populated.engine.dialect.name == "sqlite":
        assert not any(reads_run_rows(p) for p in plans), plans


def test_a_page_past_the_last_still_counts_the_matches(populated):
    with populated.session() as s:
        for filters in ({}, {"state": "succeeded"}, {"map_id": 3, "kind": "localization"}):
            args = {"state": None, "map_id": None, "kind": None, "text": None, **filters}
            assert queries.experiments.page(s, **args, limit=25, offset=25) == ([], 1)
        assert queries.experiments.page(s, state=None, map_id=4, kind=None, text=None, limit=25, offset=0) == ([], 0)
