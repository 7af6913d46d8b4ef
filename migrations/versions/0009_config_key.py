"""each run's configuration key: the leaderboard averages only runs of one configuration.

``runs.config_key`` is ``beaconlib.config_key`` of the run's normalised spec (everything but
its seed, its name and what does not change what it computes), filled in for the runs
already stored; the leaderboard's two indexes hold it after the method, so the leaderboard
still groups off an index alone; and (experiment, rmse), the experiments page's best RMSE
of each experiment.

Revision ID: 0009
Revises: 0008
"""

import json

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None

GROUP = ["map_id", "propagation", "channels", "training_preset", "protocol", "method"]
BEFORE = (["kind", *GROUP, "seed", "rmse", "num_beacons", "id"], ["kind", *GROUP, "rmse", "id"])
AFTER = (["kind", *GROUP, "config_key", "seed", "rmse", "num_beacons", "id"],
         ["kind", *GROUP, "config_key", "rmse", "id"])
BATCH = 1000


def _indexes(columns) -> None:
    op.drop_index("ix_runs_leaderboard", table_name="runs")
    op.drop_index("ix_runs_leaderboard_best", table_name="runs")
    op.create_index("ix_runs_leaderboard", "runs", columns[0])
    op.create_index("ix_runs_leaderboard_best", "runs", columns[1])


def upgrade() -> None:
    from beaconlib import config_key  # noqa: PLC0415

    op.add_column("runs", sa.Column("config_key", sa.String(32), nullable=True))
    bind = op.get_bind()
    runs = sa.table("runs", sa.column("id", sa.Integer), sa.column("spec", sa.JSON),
                    sa.column("config_key", sa.String))
    last = 0
    while True:
        rows = bind.execute(sa.select(runs.c.id, runs.c.spec).where(runs.c.id > last).order_by(runs.c.id)
                            .limit(BATCH)).all()
        if not rows:
            break
        for ident, spec in rows:
            spec = json.loads(spec) if isinstance(spec, str) else spec
            bind.execute(sa.update(runs).where(runs.c.id == ident).values(config_key=config_key(spec or {})))
        last = rows[-1][0]
    _indexes(AFTER)
    op.create_index("ix_runs_experiment_rmse", "runs", ["experiment_id", "rmse"])


def downgrade() -> None:
    op.drop_index("ix_runs_experiment_rmse", table_name="runs")
    _indexes(BEFORE)
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("config_key")
