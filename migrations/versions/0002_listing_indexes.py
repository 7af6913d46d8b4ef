"""indexes for run listings ordered by a metric, and the claim order

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_index("ix_runs_map_rmse")
        batch_op.create_index("ix_runs_map_rmse", ["map_id", "rmse", "id"], unique=False)
        batch_op.create_index("ix_runs_rmse", ["rmse", "id"], unique=False)
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.create_index("ix_jobs_run_state", ["run_id", "state"], unique=False)
        batch_op.drop_index("ix_jobs_claim")
        batch_op.create_index("ix_jobs_claim", ["state", sa.text("priority DESC"), "id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_index("ix_jobs_claim")
        batch_op.create_index("ix_jobs_claim", ["state", "priority", "id"], unique=False)
        batch_op.drop_index("ix_jobs_run_state")
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_index("ix_runs_rmse")
        batch_op.drop_index("ix_runs_map_rmse")
        batch_op.create_index("ix_runs_map_rmse", ["map_id", "rmse"], unique=False)
