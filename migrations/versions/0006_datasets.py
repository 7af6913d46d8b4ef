"""survey datasets: a summary row per uploaded survey, with the digests of its two files in
the artifact store (the generic CSV pair). A new table only: nothing stored before changes.

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "datasets",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("format", sa.String(length=20), nullable=False),
        sa.Column("transmitters", sa.Integer(), nullable=False),
        sa.Column("points", sa.Integer(), nullable=False),
        sa.Column("groups", sa.JSON(), nullable=False),
        sa.Column("dropped_readings", sa.Integer(), nullable=False),
        sa.Column("heard_fraction", sa.Float(), nullable=False),
        sa.Column("has_floors", sa.Boolean(), nullable=False),
        sa.Column("x_min", sa.Float(), nullable=False),
        sa.Column("y_min", sa.Float(), nullable=False),
        sa.Column("x_max", sa.Float(), nullable=False),
        sa.Column("y_max", sa.Float(), nullable=False),
        sa.Column("points_sha256", sa.String(length=64), nullable=False),
        sa.Column("points_size", sa.BigInteger(), nullable=False),
        sa.Column("transmitters_sha256", sa.String(length=64), nullable=False),
        sa.Column("transmitters_size", sa.BigInteger(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        # as service.models.DatasetRecord states them at this revision
        sa.CheckConstraint("format IN ('csv', 'tetam')", name="ck_datasets_format"),
        sa.CheckConstraint("transmitters >= 1 AND points >= 1 AND dropped_readings >= 0", name="ck_datasets_counts"),
        sa.CheckConstraint("heard_fraction >= 0 AND heard_fraction <= 1", name="ck_datasets_heard_fraction"),
        sa.CheckConstraint("x_min <= x_max AND y_min <= y_max", name="ck_datasets_bounding_box"),
        sa.CheckConstraint("points_size >= 0 AND transmitters_size >= 0", name="ck_datasets_sizes"),
        sa.CheckConstraint("length(points_sha256) = 64 AND length(transmitters_sha256) = 64",
                           name="ck_datasets_digests"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("name"),
    )


def downgrade() -> None:
    op.drop_table("datasets")
