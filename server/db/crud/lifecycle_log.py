"""A session's lifecycle audit entries (who started, paused, resumed, stopped, e-stopped it,
and when), read for the session report's safety section."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import AuditEntry, User


def session_lifecycle_entries(
    db: Session, session_id: int, actions: Iterable[str]
) -> Sequence[AuditEntry]:
    """Audit entries of ``actions`` that target this session, oldest first."""
    query = select(AuditEntry).where(
        AuditEntry.target == f"session:{session_id}", AuditEntry.action.in_(list(actions))
    )
    return db.scalars(query.order_by(AuditEntry.id)).all()


def roles_of(db: Session, user_ids: Iterable[int]) -> dict[int, str]:
    """The role of each account id (unknown ids are left out)."""
    ids = sorted(set(user_ids))
    if not ids:
        return {}
    rows = db.execute(select(User.id, User.role).where(User.id.in_(ids)))
    return {row.id: row.role for row in rows}
