"""indexes for the pages at 100,000 runs (benchmarks/page_latency.py): the experiments list's
filters find their experiments in indexes alone (an experiment's runs with their map and
kind; the runs of a map or kind; the jobs in a state), and the leaderboard groups its runs
per seed off an index holding every column it reads (kind, the group, seed, rmse, beacons,
id), so no run's row (with its JSON columns) is read, and finds each group's best run
walking (kind, the group, rmse, id) in order. Indexes only: nothing stored changes, and
SQLite copies no table.

Revision ID: 0007
Revises: 0006
"""

from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

GROUP = ["map_id", "propagation", "channels", "training_preset", "protocol", "method"]
LEADERBOARD_BEFORE = [*GROUP, "rmse"]
LEADERBOARD = ["kind", *GROUP, "seed", "rmse", "num_beacons", "id"]
BEST = ["kind", *GROUP, "rmse", "id"]


def upgrade() -> None:
    op.drop_index("ix_runs_leaderboard", table_name="runs")
    op.create_index("ix_runs_leaderboard", "runs", LEADERBOARD)
    op.create_index("ix_runs_leaderboard_best", "runs", BEST)
    op.drop_index("ix_runs_experiment", table_name="runs")
    op.create_index("ix_runs_experiment", "runs", ["experiment_id", "map_id", "kind", "id"])
    op.create_index("ix_runs_map_kind_experiment", "runs", ["map_id", "kind", "experiment_id"])
    op.create_index("ix_runs_kind_experiment", "runs", ["kind", "experiment_id"])
    op.create_index("ix_jobs_state_run", "jobs", ["state", "run_id"])


def downgrade() -> None:
    op.drop_index("ix_jobs_state_run", table_name="jobs")
    op.drop_index("ix_runs_kind_experiment", table_name="runs")
    op.drop_index("ix_runs_map_kind_experiment", table_name="runs")
    op.drop_index("ix_runs_experiment", table_name="runs")
    op.create_index("ix_runs_experiment", "runs", ["experiment_id"])
    op.drop_index("ix_runs_leaderboard_best", table_name="runs")
    op.drop_index("ix_runs_leaderboard", table_name="runs")
    op.create_index("ix_runs_leaderboard", "runs", LEADERBOARD_BEFORE)
