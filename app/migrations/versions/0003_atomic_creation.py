"""atomic job creation and deliveries: the job an idempotency key created,
the last callback attempt, meshes found by content

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15 20:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("idempotency") as batch:
        batch.add_column(sa.Column("job_id", sa.String(40), nullable=True))
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("callback_at", sa.Float(), nullable=True))
    op.create_index("ix_meshes_owner_sha256", "meshes", ["owner", "sha256"])


def downgrade() -> None:
    op.drop_index("ix_meshes_owner_sha256", "meshes")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("callback_at")
    with op.batch_alter_table("idempotency") as batch:
        batch.drop_column("job_id")
