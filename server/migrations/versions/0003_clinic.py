"""clinic workflow: patient record fields (affected side, notes, archive) and invitations

Revision ID: 0003
Revises: 0001
Create Date: 2026-12-16

New patient columns are added in place, never by rebuilding the table: on SQLite a rebuild
of ``patients`` (Alembic's batch mode) drops the table that sessions reference. SQLite takes
the CHECK as a column constraint of ``ALTER TABLE ... ADD COLUMN``, which
Alembic cannot emit there, hence the literal statements. Downgrading (SQLite >= 3.35)
drops the invitation table and the new columns with their data.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

UTC_TIME = sa.DateTime(timezone=True)
SIDE_CHECK = "affected_side IS NULL OR affected_side IN ('left', 'right', 'both')"


NEW_COLUMNS = ("archived_at", "notes_updated_by", "notes_updated_at", "notes", "affected_side")
SQLITE_COLUMNS = (
    "ALTER TABLE patients ADD COLUMN affected_side VARCHAR(8) "
    f"CONSTRAINT ck_patients_affected_side CHECK ({SIDE_CHECK})",
    "ALTER TABLE patients ADD COLUMN notes TEXT DEFAULT '' NOT NULL",
    "ALTER TABLE patients ADD COLUMN notes_updated_at DATETIME",
    "ALTER TABLE patients ADD COLUMN notes_updated_by VARCHAR(64)",
    "ALTER TABLE patients ADD COLUMN archived_at DATETIME",
)


def _patient_columns_postgresql() -> None:
    op.add_column("patients", sa.Column("affected_side", sa.String(length=8), nullable=True))
    op.create_check_constraint(op.f("ck_patients_affected_side"), "patients", SIDE_CHECK)
    op.add_column(
        "patients", sa.Column("notes", sa.Text(), nullable=False, server_default=sa.text("''"))
    )
    op.add_column("patients", sa.Column("notes_updated_at", UTC_TIME, nullable=True))
    op.add_column("patients", sa.Column("notes_updated_by", sa.String(length=64), nullable=True))
    op.add_column("patients", sa.Column("archived_at", UTC_TIME, nullable=True))


def upgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":
        for statement in SQLITE_COLUMNS:
            op.execute(statement)
    else:
        _patient_columns_postgresql()

    op.create_table(
        "patient_invitations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("code_sha256", sa.String(length=64), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=False),
        sa.Column("created_at", UTC_TIME, nullable=False),
        sa.Column("expires_at", UTC_TIME, nullable=False),
        sa.Column("accepted_at", UTC_TIME, nullable=True),
        sa.Column("accepted_by_id", sa.Integer(), nullable=True),
        sa.Column("revoked_at", UTC_TIME, nullable=True),
        sa.ForeignKeyConstraint(
            ["patient_id"],
            ["patients.id"],
            name=op.f("fk_patient_invitations_patient_id_patients"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["created_by_id"],
            ["users.id"],
            name=op.f("fk_patient_invitations_created_by_id_users"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["accepted_by_id"],
            ["users.id"],
            name=op.f("fk_patient_invitations_accepted_by_id_users"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_patient_invitations")),
        sa.UniqueConstraint("code_sha256", name=op.f("uq_patient_invitations_code_sha256")),
    )
    op.create_index(
        op.f("ix_patient_invitations_patient_id"), "patient_invitations", ["patient_id"]
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_patient_invitations_patient_id"), table_name="patient_invitations")
    op.drop_table("patient_invitations")
    sqlite = op.get_bind().dialect.name == "sqlite"
    for column in NEW_COLUMNS:
        if sqlite:  # in place (SQLite >= 3.35), never a table rebuild
            op.execute(f"ALTER TABLE patients DROP COLUMN {column}")
        else:
            op.drop_column("patients", column)
