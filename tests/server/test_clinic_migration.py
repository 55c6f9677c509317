"""Migration 0003 (patient record fields, invitations) on a database that already holds
patients and their sessions: the columns are added in place, nothing is lost."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

from server.db.engine import make_engine
from server.db.migrate import alembic_config, head_revision, upgrade_to_head

NOW = "2026-03-01 10:00:00"
SEED = (
    "INSERT INTO users (id, username, role, password_hash, active, created_at) "
    f"VALUES (1, 'ther', 'therapist', 'x', TRUE, '{NOW}')",
    f"INSERT INTO patients (id, code, therapist_id, created_at) VALUES (1, 'p-1', 1, '{NOW}')",
    "INSERT INTO sessions (id, patient_id, therapist_id, task, task_key, method, stage, "
    "patient_side, therapist_side, iterations, episodes, pace, seeds, parameters, status, "
    "current_iteration, current_episode, overrun_count, created_at, updated_at) VALUES "
    "(1, 1, 1, '\"triangle\"', 'triangle', 'proposed', 1, '{}', '{}', 1, 1, 'fast', '{}', "
    f"'{{}}', 'completed', 0, 0, 0, '{NOW}', '{NOW}')",
)


def test_0003_adds_the_record_fields_in_place_and_keeps_sessions(database_url: str) -> None:
    engine = make_engine(database_url)
    with engine.begin() as connection:
        command.upgrade(alembic_config(connection), "0001")
        for statement in SEED:
            connection.execute(text(statement))
    assert upgrade_to_head(engine) == head_revision()
    with engine.connect() as connection:
        row = connection.execute(
            text("SELECT code, notes, affected_side, archived_at FROM patients")
        ).one()
        sessions = connection.execute(text("SELECT patient_id FROM sessions")).scalars().all()
    assert tuple(row) == ("p-1", "", None, None)
    assert sessions == [1]
    with engine.connect() as connection, pytest.raises(IntegrityError):
        connection.execute(text("UPDATE patients SET affected_side = 'up'"))
    engine.dispose()
