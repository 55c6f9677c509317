"""Migrations match the models, apply idempotently from any cwd, and SQLite is configured."""

from __future__ import annotations

import os
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import text

from server.db.engine import make_engine, make_session_factory
from server.db.migrate import current_revision, head_revision, upgrade_to_head
from server.db.models import Base, User


def test_migrations_produce_exactly_the_models_schema(database_url: str) -> None:
    engine = make_engine(database_url)
    upgrade_to_head(engine)
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []
    engine.dispose()


def test_upgrade_is_idempotent_and_works_from_another_directory(
    database_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    engine = make_engine(database_url)
    with engine.connect() as connection:
        assert current_revision(connection) is None
    assert upgrade_to_head(engine) == head_revision()
    assert upgrade_to_head(engine) == head_revision()
    with engine.connect() as connection:
        assert current_revision(connection) == head_revision()
    engine.dispose()


def test_timestamps_come_back_timezone_aware_utc(database_url: str) -> None:
    engine = make_engine(database_url)
    upgrade_to_head(engine)
    local = datetime(2026, 3, 1, 11, 0, tzinfo=timezone(timedelta(hours=1)))
    with make_session_factory(engine)() as db:
        db.add(User(username="clock", role="admin", password_hash="x", created_at=local))
        db.commit()
    with make_session_factory(engine)() as db:
        stored = db.query(User).one().created_at
    assert stored == datetime(2026, 3, 1, 10, 0, tzinfo=UTC)
    assert stored.tzinfo == UTC
    engine.dispose()


def test_sqlite_runs_in_wal_mode_with_foreign_keys(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'nested' / 'db.sqlite'}")
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
    engine.dispose()
    assert (tmp_path / "nested").is_dir()


def test_migration_scripts_ship_inside_the_package() -> None:
    import server.db.migrate as migrate

    assert (migrate.MIGRATIONS_DIR / "env.py").is_file()
    assert migrate.MIGRATIONS_DIR.is_relative_to(Path(migrate.__file__).parent.parent)
    assert os.path.isabs(migrate.MIGRATIONS_DIR)
