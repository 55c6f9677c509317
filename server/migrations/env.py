"""Alembic environment: runs on the connection passed in ``config.attributes["connection"]``
(see ``server.db.migrate``), or on ``sqlalchemy.url`` / ``TELEREHAB_DATABASE_URL``."""

from __future__ import annotations

import os

from alembic import context
from sqlalchemy import Connection

from server.db.engine import make_engine
from server.db.models import Base

config = context.config
target_metadata = Base.metadata


def _configure(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    """Migrate on the shared connection, or open one from the configured URL."""
    shared = config.attributes.get("connection")
    if shared is not None:
        _configure(shared)
        return
    url = config.get_main_option("sqlalchemy.url") or os.environ.get("TELEREHAB_DATABASE_URL")
    if not url:
        raise RuntimeError("set sqlalchemy.url or TELEREHAB_DATABASE_URL to run migrations")
    engine = make_engine(url)
    try:
        with engine.begin() as connection:
            _configure(connection)
    finally:
        engine.dispose()


if context.is_offline_mode():
    raise RuntimeError("offline (--sql) migrations are not supported; run them online")
run_migrations_online()
