"""Engine and session factory: SQLite (WAL, foreign keys) by default, PostgreSQL by URL.

SQLite transactions start with ``BEGIN IMMEDIATE`` so that a read-then-write transaction
never fails with "database is locked" when another connection committed in between; writers
queue on ``busy_timeout`` instead. WAL keeps readers and the single writer from blocking
each other on the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from server.db.audit import advance_head, forget_appended, guard_append_only
from server.db.audit_key import AuditSigner
from server.files import private_directory, private_sqlite

SQLITE_BUSY_TIMEOUT = 15_000  # [ms]


def _json_dumps(value: Any) -> str:
    """JSON for JSON columns; NaN/inf are refused (PostgreSQL's json type rejects them)."""
    return json.dumps(value, allow_nan=False, separators=(",", ":"))


def make_engine(url: str, *, echo: bool = False) -> Engine:
    """Create an engine for ``url``; creates the parent directory of a SQLite file."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        return _sqlite_engine(url, parsed.database, echo=echo)
    return create_engine(
        url, echo=echo, json_serializer=_json_dumps, pool_pre_ping=True, pool_size=10
    )


def _sqlite_engine(url: str, database: str | None, *, echo: bool) -> Engine:
    if database and database != ":memory:":
        path = Path(database)
        if not path.parent.exists():
            private_directory(path.parent)
        private_sqlite(path)  # 0600 before SQLite opens it; its -wal/-shm inherit the mode
    engine = create_engine(
        url,
        echo=echo,
        json_serializer=_json_dumps,
        connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT / 1000},
    )
    event.listen(engine, "connect", _sqlite_on_connect)
    event.listen(engine, "begin", _sqlite_on_begin)
    return engine


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None  # SQLAlchemy emits BEGIN itself (below)
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA synchronous=FULL")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT}")
    cursor.close()


def _sqlite_on_begin(connection: Any) -> None:
    connection.exec_driver_sql("BEGIN IMMEDIATE")


def make_session_factory(
    engine: Engine, signer: AuditSigner | None = None
) -> sessionmaker[Session]:
    """Sessions that keep attribute values after commit and refuse audit-log edits; with
    ``signer`` they can append to the audit log and verify it (``server.db.audit``)."""
    info = {"audit_signer": signer} if signer is not None else {}
    factory = sessionmaker(bind=engine, expire_on_commit=False, info=info)
    event.listen(factory, "before_flush", guard_append_only)
    event.listen(factory, "after_commit", advance_head)
    event.listen(factory, "after_rollback", forget_appended)
    return factory
