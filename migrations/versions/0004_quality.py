"""quality: lot supplier/batch/date code, inspection plans, dispositions, switching states

Revision ID: 0004_quality
Revises: 0003_concurrency
Create Date: 2026-12-16
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# Ids and id references: 64 bits on PostgreSQL, SQLite's INTEGER (app.core.models.ID, 0003).
ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")

revision: str = "0004_quality"
down_revision: str | None = "0003_concurrency"  # after 0003: unique repeats, job leases, 64-bit ids
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "inspection_plans",
        sa.Column("id", ID, nullable=False),
        sa.Column("lot_id", ID, nullable=False),
        sa.Column("mode", sa.String(length=10), nullable=False),
        sa.Column("lot_size", sa.Integer(), nullable=False),
        sa.Column("level", sa.String(length=4), nullable=True),
        sa.Column("aql", sa.Float(), nullable=True),
        sa.Column("severity", sa.String(length=10), nullable=True),
        sa.Column("code_letter", sa.String(length=2), nullable=True),
        sa.Column("sample_size", sa.Integer(), nullable=False),
        sa.Column("accept", sa.Integer(), nullable=True),
        sa.Column("reject", sa.Integer(), nullable=True),
        sa.Column("source", sa.String(length=300), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("created_by", sa.String(length=200), nullable=False),
        sa.ForeignKeyConstraint(
            ["lot_id"], ["lots.id"], name=op.f("fk_inspection_plans_lot_id_lots")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_inspection_plans")),
    )
    with op.batch_alter_table("inspection_plans", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_inspection_plans_lot_id"), ["lot_id"], unique=False)

    op.create_table(
        "switching_states",
        sa.Column("id", ID, nullable=False),
        sa.Column("supplier", sa.String(length=200), nullable=False),
        sa.Column("design_id", ID, nullable=True),
        sa.Column("design_key", ID, nullable=False),  # design_id, 0 for none
        sa.Column("severity", sa.String(length=10), nullable=False),
        sa.Column("discontinued", sa.Boolean(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("state_json", sa.JSON(), nullable=False),
        sa.Column("last_lot_id", ID, nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["design_id"], ["designs.id"], name=op.f("fk_switching_states_design_id_designs")
        ),
        sa.ForeignKeyConstraint(
            ["last_lot_id"], ["lots.id"], name=op.f("fk_switching_states_last_lot_id_lots")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_switching_states")),
        # NULLs never collide in a unique constraint: design_key stands for a null design_id
        sa.UniqueConstraint("supplier", "design_key", name="uq_switching_states_supplier_design"),
    )
    op.create_table(
        "dispositions",
        sa.Column("id", ID, nullable=False),
        sa.Column("lot_id", ID, nullable=False),
        sa.Column("plan_id", ID, nullable=False),
        sa.Column("screening_id", ID, nullable=True),
        sa.Column("decision", sa.String(length=12), nullable=False),
        sa.Column("inspected", sa.Integer(), nullable=False),
        sa.Column("nonconforming", sa.Integer(), nullable=False),
        sa.Column("pending", sa.Integer(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("decided_by", sa.String(length=200), nullable=False),
        sa.Column("decided_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("overrides_id", ID, nullable=True),
        sa.Column("override_reason", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(["lot_id"], ["lots.id"], name=op.f("fk_dispositions_lot_id_lots")),
        sa.ForeignKeyConstraint(
            ["overrides_id"],
            ["dispositions.id"],
            name=op.f("fk_dispositions_overrides_id_dispositions"),
        ),
        sa.ForeignKeyConstraint(
            ["plan_id"],
            ["inspection_plans.id"],
            name=op.f("fk_dispositions_plan_id_inspection_plans"),
        ),
        sa.ForeignKeyConstraint(
            ["screening_id"],
            ["screenings.id"],
            name=op.f("fk_dispositions_screening_id_screenings"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_dispositions")),
    )
    with op.batch_alter_table("dispositions", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_dispositions_decided_at"), ["decided_at"], unique=False
        )
        batch_op.create_index(batch_op.f("ix_dispositions_lot_id"), ["lot_id"], unique=False)

    with op.batch_alter_table("lots", schema=None) as batch_op:
        batch_op.add_column(sa.Column("supplier", sa.String(length=200), nullable=True))
        batch_op.add_column(sa.Column("batch", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("date_code", sa.String(length=40), nullable=True))
        batch_op.create_index(batch_op.f("ix_lots_supplier"), ["supplier"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("lots", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_lots_supplier"))
        batch_op.drop_column("date_code")
        batch_op.drop_column("batch")
        batch_op.drop_column("supplier")
    with op.batch_alter_table("dispositions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_dispositions_lot_id"))
        batch_op.drop_index(batch_op.f("ix_dispositions_decided_at"))
    op.drop_table("dispositions")
    op.drop_table("switching_states")
    with op.batch_alter_table("inspection_plans", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_inspection_plans_lot_id"))
    op.drop_table("inspection_plans")
