"""lease tokens: a claim's proof is the digest of a random token, not the worker id

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # a job running at upgrade time has no token its worker could show: it goes back to the
    # queue (that claim not counted), as a release would do
    op.execute("UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_expires_at = NULL, "
               "attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END WHERE state = 'running'")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("lease_token_sha256", sa.String(length=64), nullable=True))
        batch_op.create_check_constraint("ck_jobs_token_iff_running",
                                         "(state = 'running') = (lease_token_sha256 IS NOT NULL)")
    _claim_index_descending()
    with op.batch_alter_table("artifacts", schema=None) as batch_op:
        # which attempt uploaded the file: a run keeps the files of the attempt that finished it
        batch_op.add_column(sa.Column("attempt", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("lease_sha256", sa.String(length=64), nullable=True))


def _claim_index_descending() -> None:
    # SQLite's batch mode re-creates the table and its indexes from reflection, which loses
    # the DESC of the claim index (claims would sort the queue again): make it anew
    op.drop_index("ix_jobs_claim", table_name="jobs")
    op.create_index("ix_jobs_claim", "jobs", ["state", sa.text("priority DESC"), "id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("artifacts", schema=None) as batch_op:
        batch_op.drop_column("lease_sha256")
        batch_op.drop_column("attempt")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_constraint("ck_jobs_token_iff_running", type_="check")
        batch_op.drop_column("lease_token_sha256")
    _claim_index_descending()
