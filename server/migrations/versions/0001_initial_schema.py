"""initial schema: users, patients, skill models, sessions, iterations, episodes, audit log

Revision ID: 0001
Revises:
Create Date: 2026-12-13

The audit log is append-only: triggers refuse UPDATE and DELETE (and TRUNCATE on PostgreSQL).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

UTC_TIME = sa.DateTime(timezone=True)

SQLITE_TRIGGERS = (
    "CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log "
    "BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END",
    "CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log "
    "BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END",
)
POSTGRES_TRIGGERS = (
    "CREATE FUNCTION audit_log_append_only() RETURNS trigger LANGUAGE plpgsql AS $$ "
    "BEGIN RAISE EXCEPTION 'audit_log is append-only'; END; $$",
    "CREATE TRIGGER audit_log_no_change BEFORE UPDATE OR DELETE ON audit_log "
    "FOR EACH ROW EXECUTE FUNCTION audit_log_append_only()",
    "CREATE TRIGGER audit_log_no_truncate BEFORE TRUNCATE ON audit_log "
    "FOR EACH STATEMENT EXECUTE FUNCTION audit_log_append_only()",
)


def _pk(table: str) -> sa.PrimaryKeyConstraint:
    return sa.PrimaryKeyConstraint("id", name=op.f(f"pk_{table}"))


def _fk(table: str, column: str, target: str, ondelete: str) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint(
        [column], [f"{target}.id"], name=op.f(f"fk_{table}_{column}_{target}"), ondelete=ondelete
    )


def upgrade() -> None:
    _create_audit_log()
    _create_users()
    _create_patients()
    _create_skill_models()
    _create_sessions()
    _create_episodes()
    _create_iterations()
    triggers = POSTGRES_TRIGGERS if op.get_bind().dialect.name == "postgresql" else SQLITE_TRIGGERS
    for statement in triggers:
        op.execute(statement)


def _create_audit_log() -> None:
    op.create_table(
        "audit_log",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("time", UTC_TIME, nullable=False),
        sa.Column("actor_id", sa.Integer(), nullable=True),
        sa.Column("actor", sa.String(length=64), nullable=True),
        sa.Column("action", sa.String(length=64), nullable=False),
        sa.Column("target", sa.String(length=128), nullable=True),
        sa.Column("details", sa.JSON(), nullable=False),
        sa.Column("prev_hash", sa.String(length=64), nullable=False),
        sa.Column("hash", sa.String(length=64), nullable=False),
        _pk("audit_log"),
    )
    op.create_index(op.f("ix_audit_log_action"), "audit_log", ["action"])
    op.create_index(op.f("ix_audit_log_time"), "audit_log", ["time"])


def _create_users() -> None:
    op.create_table(
        "users",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column("created_at", UTC_TIME, nullable=False),
        sa.CheckConstraint("role IN ('admin', 'therapist', 'patient')", name=op.f("ck_users_role")),
        _pk("users"),
        sa.UniqueConstraint("username", name=op.f("uq_users_username")),
    )


def _create_patients() -> None:
    op.create_table(
        "patients",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("code", sa.String(length=64), nullable=False),
        sa.Column("therapist_id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column("created_at", UTC_TIME, nullable=False),
        _fk("patients", "therapist_id", "users", "RESTRICT"),
        _fk("patients", "user_id", "users", "SET NULL"),
        _pk("patients"),
        sa.UniqueConstraint("therapist_id", "code", name=op.f("uq_patients_therapist_id_code")),
        sa.UniqueConstraint("user_id", name=op.f("uq_patients_user_id")),
    )
    op.create_index(op.f("ix_patients_therapist_id"), "patients", ["therapist_id"])


def _create_skill_models() -> None:
    op.create_table(
        "skill_models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("owner_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=True),
        sa.Column("task", sa.JSON(), nullable=False),
        sa.Column("task_key", sa.Text(), nullable=False),
        sa.Column("source_session_ids", sa.JSON(), nullable=False),
        sa.Column("model", sa.JSON(), nullable=False),
        sa.Column("created_at", UTC_TIME, nullable=False),
        _fk("skill_models", "owner_id", "users", "RESTRICT"),
        _pk("skill_models"),
    )
    op.create_index(op.f("ix_skill_models_owner_id"), "skill_models", ["owner_id"])


def _create_sessions() -> None:
    op.create_table(
        "sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("therapist_id", sa.Integer(), nullable=False),
        sa.Column("task", sa.JSON(), nullable=False),
        sa.Column("task_key", sa.Text(), nullable=False),
        sa.Column("method", sa.String(length=16), nullable=False),
        sa.Column("stage", sa.Integer(), nullable=False),
        sa.Column("patient_side", sa.JSON(), nullable=False),
        sa.Column("therapist_side", sa.JSON(), nullable=False),
        sa.Column("skill_id", sa.Integer(), nullable=True),
        sa.Column("iterations", sa.Integer(), nullable=False),
        sa.Column("episodes", sa.Integer(), nullable=False),
        sa.Column("pace", sa.String(length=16), nullable=False),
        sa.Column("seeds", sa.JSON(), nullable=False),
        sa.Column("parameters", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("status_reason", sa.String(length=500), nullable=True),
        sa.Column("current_iteration", sa.Integer(), nullable=False),
        sa.Column("current_episode", sa.Integer(), nullable=False),
        sa.Column("overrun_count", sa.Integer(), nullable=False),
        sa.Column("created_at", UTC_TIME, nullable=False),
        sa.Column("updated_at", UTC_TIME, nullable=False),
        sa.Column("started_at", UTC_TIME, nullable=True),
        sa.Column("ended_at", UTC_TIME, nullable=True),
        sa.CheckConstraint(
            "method IN ('proposed', 'baseline1', 'baseline2', 'reproduced')",
            name=op.f("ck_sessions_method"),
        ),
        sa.CheckConstraint("pace IN ('realtime', 'fast')", name=op.f("ck_sessions_pace")),
        sa.CheckConstraint(
            "status IN ('created', 'running', 'paused', 'completed', 'stopped', 'faulted', "
            "'interrupted')",
            name=op.f("ck_sessions_status"),
        ),
        _fk("sessions", "patient_id", "patients", "RESTRICT"),
        _fk("sessions", "skill_id", "skill_models", "RESTRICT"),
        _fk("sessions", "therapist_id", "users", "RESTRICT"),
        _pk("sessions"),
    )
    op.create_index(op.f("ix_sessions_patient_id"), "sessions", ["patient_id"])
    op.create_index(op.f("ix_sessions_status"), "sessions", ["status"])


def _create_episodes() -> None:
    op.create_table(
        "episodes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("record", sa.LargeBinary(), nullable=False),
        sa.Column("record_sha256", sa.String(length=64), nullable=False),
        sa.Column("record_meta", sa.JSON(), nullable=False),
        sa.Column("started_at", UTC_TIME, nullable=True),
        sa.Column("created_at", UTC_TIME, nullable=False),
        _fk("episodes", "session_id", "sessions", "CASCADE"),
        _pk("episodes"),
        sa.UniqueConstraint(
            "session_id", "iteration", "index", name=op.f("uq_episodes_session_id_iteration_index")
        ),
    )


def _create_iterations() -> None:
    op.create_table(
        "iterations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("reference", sa.LargeBinary(), nullable=False),
        sa.Column("gmr", sa.LargeBinary(), nullable=True),
        sa.Column("via_points", sa.JSON(), nullable=False),
        sa.Column("therapist_state", sa.LargeBinary(), nullable=True),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("checksums", sa.JSON(), nullable=False),
        sa.Column("created_at", UTC_TIME, nullable=False),
        _fk("iterations", "session_id", "sessions", "CASCADE"),
        _pk("iterations"),
        sa.UniqueConstraint("session_id", "index", name=op.f("uq_iterations_session_id_index")),
    )


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("DROP TRIGGER IF EXISTS audit_log_no_truncate ON audit_log")
        op.execute("DROP TRIGGER IF EXISTS audit_log_no_change ON audit_log")
        op.execute("DROP FUNCTION IF EXISTS audit_log_append_only()")
    for table in ("iterations", "episodes", "sessions", "skill_models", "patients", "users"):
        op.drop_table(table)
    op.drop_table("audit_log")
