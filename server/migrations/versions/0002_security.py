"""security: token versions, incidents, partial episodes, stable status reason codes

Revision ID: 0002
Revises: 0001
Create Date: 2027-01-10

* ``users.token_version``: tokens carry it; deactivation, password change and log-out bump it.
* ``sessions.status_reason_code``: a stable code beside the human ``status_reason``.
* ``episodes.partial``: an episode cut short by a stop or e-stop, kept as evidence.
* ``incidents``: every pause, resume, stop, e-stop, fault, safety-limit event, interruption
  and link loss of a session.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


UTC_TIME = sa.DateTime(timezone=True)
INCIDENT_KINDS = (
    "'pause', 'resume', 'stop', 'estop', 'patient_stop', 'fault', 'safety_limit', "
    "'interrupted', 'link_loss'"
)
ACTOR_ROLES = "'admin', 'therapist', 'patient', 'system', 'worker'"


def upgrade() -> None:
    op.add_column(
        "users",
        sa.Column("token_version", sa.Integer(), nullable=False, server_default="0"),
    )
    op.add_column("sessions", sa.Column("status_reason_code", sa.String(64), nullable=True))
    op.add_column(
        "episodes",
        sa.Column("partial", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    _create_incidents()


def _create_incidents() -> None:
    op.create_table(
        "incidents",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("actor_id", sa.Integer(), nullable=True),
        sa.Column("actor_role", sa.String(length=16), nullable=False),
        sa.Column("at", UTC_TIME, nullable=False),
        sa.Column("session_time", sa.Float(), nullable=True),
        sa.Column("iteration", sa.Integer(), nullable=True),
        sa.Column("episode", sa.Integer(), nullable=True),
        sa.Column("reason_code", sa.String(length=64), nullable=False),
        sa.Column("message", sa.String(length=500), nullable=False),
        sa.Column("ended_at", UTC_TIME, nullable=True),
        sa.Column("duration", sa.Float(), nullable=True),
        sa.Column("details", sa.JSON(), nullable=False),
        sa.CheckConstraint(f"kind IN ({INCIDENT_KINDS})", name=op.f("ck_incidents_kind")),
        sa.CheckConstraint(
            f"actor_role IN ({ACTOR_ROLES})", name=op.f("ck_incidents_actor_role")
        ),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["sessions.id"],
            name=op.f("fk_incidents_session_id_sessions"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_incidents")),
    )
    op.create_index(op.f("ix_incidents_session_id"), "incidents", ["session_id"])


def downgrade() -> None:
    op.drop_index(op.f("ix_incidents_session_id"), table_name="incidents")
    op.drop_table("incidents")
    with op.batch_alter_table("episodes") as batch:
        batch.drop_column("partial")
    with op.batch_alter_table("sessions") as batch:
        batch.drop_column("status_reason_code")
    with op.batch_alter_table("users") as batch:
        batch.drop_column("token_version")
