"""Skill models (fitted from completed sessions; used by ``reproduced`` sessions)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session

from server.db.audit import append_audit
from server.db.crud.access import visible_skills
from server.db.crud.pagination import page
from server.db.jsonsafe import json_safe
from server.db.models import SkillModel, User


def create_skill(
    db: Session,
    owner: User,
    *,
    task: Any,
    task_key: str,
    source_session_ids: Sequence[int],
    model: dict[str, Any],
    name: str | None = None,
) -> SkillModel:
    """Store a fitted model and audit it (flushes; the caller commits)."""
    row = SkillModel(
        owner_id=owner.id,
        name=name,
        task=json_safe(task),
        task_key=task_key,
        source_session_ids=list(source_session_ids),
        model=json_safe(model),
    )
    db.add(row)
    db.flush()
    append_audit(
        db,
        "skill.fit",
        actor=owner,
        target=f"skill:{row.id}",
        details={"task": row.task, "source_session_ids": row.source_session_ids},
    )
    return row


def get_visible_skill(db: Session, skill_id: int, viewer: User) -> SkillModel | None:
    """The model if ``viewer`` may use it; ``None`` for unknown and foreign ids alike."""
    return db.scalar(visible_skills(viewer).where(SkillModel.id == skill_id))


def list_visible_skills(
    db: Session, viewer: User, *, limit: int, offset: int
) -> tuple[Sequence[SkillModel], int]:
    return page(db, visible_skills(viewer), limit=limit, offset=offset, order_by=SkillModel.id)
