"""jobs carry a group key: the runs of one sweep that can train as one model (same map,
kind, channels, architecture, iteration count and batch size) share it, and a claim with
``max_jobs`` > 1 hands out queued jobs of one key together. Jobs stored before keep NULL
(claimed one at a time, as before).

Revision ID: 0005
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # a nullable column and an index: SQLite adds both in place (no table copy)
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("group_key", sa.String(80), nullable=True))
        batch_op.create_index("ix_jobs_group", ["group_key", "state", "priority", "id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_index("ix_jobs_group")
        batch_op.drop_column("group_key")
