"""runs record their seed, training preset and evaluation protocol (the leaderboard groups by
them), filled in for the runs already stored from their specs

Revision ID: 0004
Revises: 0003
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def _protocol(evaluation: dict) -> str:
    """As ``beaconlib.specs.protocol_label`` was at this revision (kept here: a migration must
    not change meaning when the code does)."""
    label = f"grid {evaluation['step']:g}+{evaluation['offset']:g}, {evaluation['draws']} draws, " \
            f"block {evaluation['block']}"
    return label + (", continuous phases" if evaluation.get("phase_draws") == "continuous" else "")


def upgrade() -> None:
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("seed", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("training_preset", sa.String(20), nullable=True))
        batch_op.add_column(sa.Column("protocol", sa.String(200), nullable=True))
    runs = sa.table("runs", sa.column("id", sa.Integer), sa.column("spec", sa.JSON), sa.column("seed", sa.Integer),
                    sa.column("training_preset", sa.String), sa.column("protocol", sa.String))
    conn = op.get_bind()
    for run_id, spec in conn.execute(sa.select(runs.c.id, runs.c.spec)).all():
        spec = spec if isinstance(spec, dict) else {}
        training, evaluation = spec.get("training") or {}, spec.get("evaluation") or {}
        known = all(k in evaluation for k in ("step", "offset", "draws", "block"))
        conn.execute(runs.update().where(runs.c.id == run_id).values(
            seed=int(spec.get("seed", 0)), training_preset=str(training.get("preset", "quick")),
            protocol=_protocol(evaluation) if known else "unknown"))
    # the columns stay nullable in the table: making them NOT NULL would make SQLite's batch
    # mode copy the table, and dropping the old one cascades to its jobs and metrics (the
    # service always sets them; the rows above were filled in)
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_index("ix_runs_leaderboard")
        batch_op.create_index("ix_runs_leaderboard", ["map_id", "propagation", "channels", "training_preset",
                                                      "protocol", "method", "rmse"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_index("ix_runs_leaderboard")
        batch_op.create_index("ix_runs_leaderboard", ["map_id", "propagation", "channels", "method", "rmse"],
                              unique=False)
        batch_op.drop_column("protocol")
        batch_op.drop_column("training_preset")
        batch_op.drop_column("seed")
