"""screening_reads (what a screening's first view reads: the lot's recordings counted when
it was screened, and the compact form of what the lot page shows of it)

Revision ID: 0008_screening_reads
Revises: 0007_sequential_plans
Create Date: 2026-12-22
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008_screening_reads"
down_revision: str | None = "0007_sequential_plans"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Null for the screenings stored before: the page counts and draws those from scratch.
    with op.batch_alter_table("screenings", schema=None) as batch_op:
        batch_op.add_column(sa.Column("recordings_json", sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column("view_json", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("screenings", schema=None) as batch_op:
        batch_op.drop_column("view_json")
        batch_op.drop_column("recordings_json")
