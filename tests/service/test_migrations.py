import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text
from sqlalchemy.exc import IntegrityError

from service.migrate import alembic_config, upgrade
from service.models import Base


def insert_experiment_and_run(conn) -> None:
    """Experiment 1 with run 1 on map 1, in raw SQL (the schema as the migrations left it)."""
    conn.execute(text("INSERT INTO experiments (name, submitted, spec, priority, body_sha256, created_at) "
                      "VALUES ('e', '{}', '{}', 0, 'x', CURRENT_TIMESTAMP)"))
    recorded = {c["name"] for c in inspect(conn).get_columns("runs")} >= {"seed", "training_preset", "protocol"}
    extra = (", seed, training_preset, protocol", ", 0, 'quick', 'p'") if recorded else ("", "")
    conn.execute(text(f"INSERT INTO runs (experiment_id, map_id, sweep_point, spec, kind, method, propagation, "
                      f"channels, created_at{extra[0]}) VALUES (1, 1, '{{}}', '{{}}', 'localization', 'm', 'standard', "
                      f"8, CURRENT_TIMESTAMP{extra[1]})"))


def test_upgrade_from_empty_has_no_drift(database_url):
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        assert diff == []
        assert set(inspect(conn).get_table_names()) >= {"maps", "experiments", "runs", "jobs", "metric_points",
                                                         "artifacts", "alembic_version"}
        assert conn.execute(text("SELECT count(*) FROM maps WHERE builtin")).scalar() == 3
    engine.dispose()
    upgrade(database_url)  # idempotent at head


def test_database_enforces_job_states(database_url):
    import pytest
    from sqlalchemy.exc import IntegrityError

    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
    for bad in ("'exploded', 0, NULL, NULL", "'running', 1, NULL, NULL", "'queued', -1, NULL, NULL"):
        state, attempts, owner, expiry = (p.strip() for p in bad.split(","))
        with pytest.raises(IntegrityError), engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, lease_owner, lease_expires_at, "
                f"cancel_requested, progress, created_at) VALUES (1, {state}, 0, {attempts}, 3, {owner}, {expiry}, "
                "false, 0, CURRENT_TIMESTAMP)"))
    engine.dispose()


def test_0003_requeues_running_jobs_and_keeps_the_claim_order(database_url):
    """A job running when lease tokens arrive has no token its worker could show: it goes back
    to the queue, that claim not counted; and the claim index keeps priority DESC (SQLite's
    batch mode re-creates the table's indexes from reflection, which dropped the DESC)."""
    upgrade(database_url, "0002")
    engine = create_engine(database_url)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
        conn.execute(text("INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, lease_owner, "
                          "lease_expires_at, cancel_requested, progress, created_at) VALUES (1, 'running', 0, 1, 3, "
                          "'old-worker', CURRENT_TIMESTAMP, false, 0.5, CURRENT_TIMESTAMP)"))
    upgrade(database_url)
    with engine.connect() as conn:
        row = conn.execute(text("SELECT state, attempts, lease_owner, lease_token_sha256 FROM jobs")).one()
        assert tuple(row) == ("queued", 0, None, None)
        if engine.dialect.name == "postgresql":
            index = conn.execute(text("SELECT indexdef FROM pg_indexes WHERE indexname = 'ix_jobs_claim'")).scalar()
        else:
            index = conn.execute(text("SELECT sql FROM sqlite_master WHERE name = 'ix_jobs_claim'")).scalar()
        assert "priority DESC" in index, index
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        assert diff == []
    engine.dispose()


def test_a_running_job_without_a_lease_token_is_refused_by_the_database(database_url):
    import pytest
    from sqlalchemy.exc import IntegrityError

    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
    insert = ("INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, lease_owner, lease_expires_at, "
              "lease_token_sha256, cancel_requested, progress, created_at) VALUES (1, :state, 0, 1, 3, :owner, "
              ":expires, :token, false, 0, CURRENT_TIMESTAMP)")
    from datetime import UTC, datetime

    t = datetime.now(UTC)
    for state, owner, expires, token in (("running", "w", t, None), ("queued", None, None, "f" * 64)):
        with pytest.raises(IntegrityError), engine.begin() as conn:
            conn.execute(text(insert), {"state": state, "owner": owner, "expires": expires, "token": token})
    with engine.begin() as conn:  # the legal form
        conn.execute(text(insert), {"state": "running", "owner": "w", "expires": t, "token": "f" * 64})
    engine.dispose()


def test_0004_records_seed_preset_and_protocol_of_the_runs_already_stored(database_url):
    upgrade(database_url, "0003")
    engine = create_engine(database_url)
    spec = ('{"seed": 7, "training": {"preset": "paper"}, "evaluation": {"step": 0.004, "offset": 0.001, '
            '"draws": 100, "block": 20, "phase_draws": "continuous"}}')
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
        conn.execute(text("UPDATE runs SET spec = :s WHERE id = 1"), {"s": spec})
    engine.dispose()
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.connect() as conn:
        row = conn.execute(text("SELECT seed, training_preset, protocol FROM runs WHERE id = 1")).one()
    engine.dispose()
    assert tuple(row) == (7, "paper", "grid 0.004+0.001, 100 draws, block 20, continuous phases")


def test_0004_keeps_every_job_of_the_runs_it_extends(database_url):
    """Adding the columns must not copy the runs table: on SQLite dropping the old copy
    cascades to the jobs (the runs' foreign keys), which a migration must never lose."""
    upgrade(database_url, "0003")
    engine = create_engine(database_url)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
        conn.execute(text("INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, cancel_requested, "
                          "progress, created_at) VALUES (1, 'queued', 0, 0, 3, false, 0, CURRENT_TIMESTAMP)"))
    upgrade(database_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM jobs")).scalar() == 1
    engine.dispose()


DATASET_COLUMNS = ("name, format, transmitters, points, groups, dropped_readings, heard_fraction, has_floors, "
                   "x_min, y_min, x_max, y_max, points_sha256, points_size, transmitters_sha256, transmitters_size, "
                   "created_at")
GOOD_DATASET = {"name": "d", "format": "csv", "transmitters": 3, "points": 10, "groups": '["a"]', "dropped": 0,
                "heard": 0.5, "floors": False, "x0": 0.0, "y0": 0.0, "x1": 1.0, "y1": 2.0, "psha": "a" * 64,
                "psize": 100, "tsha": "b" * 64, "tsize": 20}
INSERT_DATASET = text(f"INSERT INTO datasets ({DATASET_COLUMNS}) VALUES (:name, :format, :transmitters, :points, "
                      ":groups, :dropped, :heard, :floors, :x0, :y0, :x1, :y1, :psha, :psize, :tsha, :tsize, "
                      "CURRENT_TIMESTAMP)")


def stored_at(database_url: str, revision: str, job: str):
    """An engine on the database migrated to ``revision``, holding experiment 1 with run 1 and
    its job (``job``: the values after run_id of an INSERT of state, priority, attempts,
    max_attempts, cancel_requested, progress, created_at and group_key)."""
    upgrade(database_url, revision)
    engine = create_engine(database_url)
    with engine.begin() as conn:
        insert_experiment_and_run(conn)
        conn.execute(text("INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, cancel_requested, "
                          f"progress, created_at, group_key) VALUES (1, {job})"))
    return engine


def test_0006_adds_datasets_and_keeps_what_0005_stored(database_url):
    engine = stored_at(database_url, "0005", "'queued', 0, 0, 3, false, 0, CURRENT_TIMESTAMP, '1:k'")
    upgrade(database_url)
    with engine.connect() as conn:
        counts = [conn.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in ("experiments", "runs", "jobs")]
        assert counts == [1, 1, 1]
        assert conn.execute(text("SELECT group_key FROM jobs")).scalar() == "1:k"
        assert conn.execute(text("SELECT count(*) FROM datasets")).scalar() == 0
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    engine.dispose()


def test_0007_adds_the_pages_indexes_keeps_the_rows_and_goes_back(database_url):
    engine = stored_at(database_url, "0006", "'succeeded', 0, 1, 3, false, 1, CURRENT_TIMESTAMP, NULL")
    upgrade(database_url, "0007")

    def indexes(conn) -> dict[str, list[str]]:
        return {ix["name"]: ix["column_names"] for table in ("runs", "jobs") for ix in inspect(conn).get_indexes(table)}

    with engine.connect() as conn:
        found = indexes(conn)
        assert found["ix_runs_leaderboard"][:8] == ["kind", "map_id", "propagation", "channels", "training_preset",
                                                    "protocol", "method", "seed"]
        assert found["ix_runs_leaderboard_best"][-2:] == ["rmse", "id"]
        assert found["ix_runs_map_kind_experiment"] == ["map_id", "kind", "experiment_id"]
        assert found["ix_jobs_state_run"] == ["state", "run_id"]
        assert [conn.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in ("runs", "jobs")] == [1, 1]
    command.downgrade(alembic_config(database_url), "0006")
    with engine.connect() as conn:
        found = indexes(conn)
        assert "ix_jobs_state_run" not in found and "ix_runs_leaderboard_best" not in found
        assert found["ix_runs_leaderboard"][0] == "map_id"
        assert conn.execute(text("SELECT count(*) FROM runs")).scalar() == 1
    engine.dispose()
    upgrade(database_url)  # and forward again


@pytest.mark.parametrize("bad", [
    {"format": "xlsx"}, {"transmitters": 0}, {"points": 0}, {"dropped": -1}, {"heard": 1.5}, {"heard": -0.1},
    {"x0": 2.0}, {"y1": -1.0}, {"psize": -1}, {"tsha": "short"},
])
def test_the_database_refuses_a_dataset_row_that_breaks_an_invariant(database_url, bad):
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.begin() as conn:
        conn.execute(INSERT_DATASET, GOOD_DATASET)  # the legal form
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(INSERT_DATASET, {**GOOD_DATASET, "name": "other", **bad})
    with pytest.raises(IntegrityError), engine.begin() as conn:  # names are unique
        conn.execute(INSERT_DATASET, GOOD_DATASET)
    engine.dispose()


def test_0008_keeps_every_row_gives_no_id_twice_and_goes_back(database_url):
    """From 0005 in one go (0006 and 0007's statements open the transaction 0008 runs in): on
    SQLite the rebuilt tables keep every row, and every row that refers to them (a dropped
    table with foreign keys on would have taken the job, the points and the files with it);
    a deleted run's id is not given again; the sessions table and the results counter exist."""
    engine = stored_at(database_url, "0005", "'succeeded', 0, 1, 3, false, 1, CURRENT_TIMESTAMP, NULL")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO metric_points (run_id, name, iteration, value) VALUES (1, 'loss', 1, 0.5)"))
        conn.execute(text("INSERT INTO artifacts (run_id, name, size, sha256, content_type, created_at) "
                          "VALUES (1, 'result.json', 2, 'x', 'application/json', CURRENT_TIMESTAMP)"))
    upgrade(database_url)
    tables = ("maps", "experiments", "runs", "jobs", "metric_points", "artifacts")

    def counts(conn):
        return [conn.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in tables]

    with engine.begin() as conn:
        assert counts(conn) == [3, 1, 1, 1, 1, 1]
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
        assert conn.execute(text("SELECT value FROM counters WHERE name = 'results'")).scalar() == 0
        assert "web_sessions" in inspect(conn).get_table_names()
        insert_experiment_and_run(conn)  # run 2
        conn.execute(text("DELETE FROM runs WHERE id = 2"))
        insert_experiment_and_run(conn)
        assert conn.execute(text("SELECT max(id) FROM runs")).scalar() == 3
    command.downgrade(alembic_config(database_url), "0007")
    with engine.connect() as conn:
        assert counts(conn) == [3, 3, 2, 1, 1, 1]
        assert "counters" not in inspect(conn).get_table_names()
    engine.dispose()
    upgrade(database_url)  # and forward again


def test_0009_gives_every_stored_run_its_configuration_and_groups_the_leaderboard_by_it(database_url):
    from beaconlib import config_key

    engine = stored_at(database_url, "0008", "'succeeded', 0, 1, 3, false, 1, CURRENT_TIMESTAMP, NULL")
    with engine.begin() as conn:
        conn.execute(text("""UPDATE runs SET spec = '{"preset": "smoke", "seed": 3, "training": {"iterations": 7}}'"""))
    upgrade(database_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT config_key FROM runs")).scalar() == config_key(
            {"preset": "smoke", "seed": 3, "training": {"iterations": 7}})
        found = {ix["name"]: ix["column_names"] for ix in inspect(conn).get_indexes("runs")}
        assert found["ix_runs_leaderboard"][7:9] == ["config_key", "seed"]
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    command.downgrade(alembic_config(database_url), "0008")
    with engine.connect() as conn:
        assert "config_key" not in {c["name"] for c in inspect(conn).get_columns("runs")}
    engine.dispose()
    upgrade(database_url)
