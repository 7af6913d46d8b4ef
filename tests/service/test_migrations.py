from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

from service.migrate import upgrade
from service.models import Base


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
        conn.execute(text("INSERT INTO experiments (name, submitted, spec, priority, body_sha256, created_at) "
                          "VALUES ('e', '{}', '{}', 0, 'x', CURRENT_TIMESTAMP)"))
        conn.execute(text("INSERT INTO runs (experiment_id, map_id, sweep_point, spec, kind, method, propagation, "
                          "channels, created_at) VALUES (1, 1, '{}', '{}', 'localization', 'm', 'standard', 8, "
                          "CURRENT_TIMESTAMP)"))
    for bad in ("'exploded', 0, NULL, NULL", "'running', 1, NULL, NULL", "'queued', -1, NULL, NULL"):
        state, attempts, owner, expiry = (p.strip() for p in bad.split(","))
        with pytest.raises(IntegrityError), engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO jobs (run_id, state, priority, attempts, max_attempts, lease_owner, lease_expires_at, "
                f"cancel_requested, progress, created_at) VALUES (1, {state}, 0, {attempts}, 3, {owner}, {expiry}, "
                "false, 0, CURRENT_TIMESTAMP)"))
    engine.dispose()
