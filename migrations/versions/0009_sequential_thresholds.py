"""sequential_plans: the stopping thresholds, Wald's or calibrated by simulation (their scales);
screenings: a sequential lot's calls and paths as columns, for the lot page

Revision ID: 0009_sequential_thresholds
Revises: 0008_screening_reads
Create Date: 2026-12-22
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009_sequential_thresholds"
down_revision: str | None = "0008_screening_reads"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("sequential_plans") as batch:
        # The plans stored before: Wald's thresholds, as they were prepared.
        batch.add_column(
            sa.Column("thresholds", sa.String(length=12), nullable=False, server_default="wald")
        )
        batch.add_column(sa.Column("fail_scale", sa.Float(), nullable=True))
        batch.add_column(sa.Column("pass_scale", sa.Float(), nullable=True))
    with op.batch_alter_table("screenings") as batch:
        batch.add_column(sa.Column("sequential_json", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("screenings") as batch:
        batch.drop_column("sequential_json")
    with op.batch_alter_table("sequential_plans") as batch:
        batch.drop_column("pass_scale")
        batch.drop_column("fail_scale")
        batch.drop_column("thresholds")
