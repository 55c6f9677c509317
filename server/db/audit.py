"""The append-only, hash-chained audit log.

Each entry's ``hash`` is SHA-256 over the previous entry's hash and a canonical JSON of the
entry, so removing or editing a row breaks the chain (``verify_chain``). Appends are
serialised: ``BEGIN IMMEDIATE`` on SQLite, a transaction-scoped advisory lock on PostgreSQL.
UPDATE/DELETE are refused by database triggers (migration 0001) and by ``guard_append_only``
for ORM sessions.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from server.db.jsonsafe import json_safe
from server.db.models import AuditEntry, User
from server.db.types import iso_z, utcnow

GENESIS_HASH = "0" * 64
AUDIT_LOCK_KEY = 7_351_002  # arbitrary, constant advisory-lock id for audit appends


class AuditLogImmutableError(Exception):
    """Raised when code tries to change or delete an audit entry."""


@dataclass(frozen=True)
class ChainReport:
    """Result of ``verify_chain``: ``first_bad_id`` is None when the chain is intact."""

    entries: int
    first_bad_id: int | None


def entry_hash(
    prev_hash: str,
    time: datetime,
    actor_id: int | None,
    actor: str | None,
    action: str,
    target: str | None,
    details: dict[str, Any],
) -> str:
    """The chained SHA-256 of one entry."""
    payload = json.dumps(
        [iso_z(time), actor_id, actor, action, target, details],
        sort_keys=True,
        separators=(",", ":"),
        allow_nan=False,
    )
    return hashlib.sha256((prev_hash + payload).encode()).hexdigest()


def _lock(db: Session) -> None:
    if db.get_bind().dialect.name == "postgresql":
        db.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": AUDIT_LOCK_KEY})


def append_audit(
    db: Session,
    action: str,
    *,
    actor: User | None = None,
    target: str | None = None,
    details: dict[str, Any] | None = None,
) -> AuditEntry:
    """Add an entry to the current transaction (the caller commits)."""
    _lock(db)
    prev = db.scalar(select(AuditEntry.hash).order_by(AuditEntry.id.desc()).limit(1))
    safe_details = json_safe(details or {})
    entry = AuditEntry(
        time=utcnow(),
        actor_id=actor.id if actor else None,
        actor=actor.username if actor else None,
        action=action,
        target=target,
        details=safe_details,
        prev_hash=prev or GENESIS_HASH,
    )
    entry.hash = entry_hash(
        entry.prev_hash, entry.time, entry.actor_id, entry.actor, action, target, safe_details
    )
    db.add(entry)
    db.flush()
    return entry


def list_audit(
    db: Session, *, limit: int, offset: int, action: str | None = None
) -> tuple[Sequence[AuditEntry], int]:
    """Entries, newest first, and the total count."""
    query = select(AuditEntry)
    count = select(func.count()).select_from(AuditEntry)
    if action is not None:
        query = query.where(AuditEntry.action == action)
        count = count.where(AuditEntry.action == action)
    rows = db.scalars(query.order_by(AuditEntry.id.desc()).limit(limit).offset(offset)).all()
    return rows, int(db.scalar(count) or 0)


def verify_chain(db: Session) -> ChainReport:
    """Recompute every hash in id order; report the first entry that does not match."""
    prev = GENESIS_HASH
    count = 0
    for entry in db.scalars(select(AuditEntry).order_by(AuditEntry.id)).yield_per(500):
        count += 1
        expected = entry_hash(
            prev, entry.time, entry.actor_id, entry.actor, entry.action, entry.target, entry.details
        )
        if entry.prev_hash != prev or entry.hash != expected:
            return ChainReport(entries=count, first_bad_id=entry.id)
        prev = entry.hash
    return ChainReport(entries=count, first_bad_id=None)


def guard_append_only(session: Session, _context: Any, _instances: Any) -> None:
    """``before_flush`` hook: refuse ORM updates or deletes of audit entries."""
    changed = [o for o in (*session.dirty, *session.deleted) if isinstance(o, AuditEntry)]
    if any(o in session.deleted or session.is_modified(o) for o in changed):
        raise AuditLogImmutableError("the audit log is append-only; entries cannot change")
