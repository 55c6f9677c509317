"""Skill models (fitted from completed sessions; used by ``reproduced`` sessions)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.audit import append_audit
from server.db.crud.access import visible_skills
from server.db.crud.pagination import page
from server.db.jsonsafe import json_safe
from server.db.models import SkillModel, TherapySession, User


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


def rename_skill(db: Session, row: SkillModel, name: str | None, actor: User) -> SkillModel:
    """Give a model another name (None: unnamed) and audit it (the caller commits)."""
    old, row.name = row.name, name
    db.flush()
    append_audit(
        db, "skill.rename", actor=actor, target=f"skill:{row.id}", details={"from": old, "to": name}
    )
    return row


def sessions_using_skill(db: Session, skill_id: int) -> list[int]:
    """Ids of the sessions that ran (or will run) with the model."""
    query = select(TherapySession.id).where(TherapySession.skill_id == skill_id)
    return list(db.scalars(query.order_by(TherapySession.id)))


def delete_skill(db: Session, row: SkillModel, actor: User) -> None:
    """Delete an unused model and audit it (the caller checks it is unused and commits)."""
    details = {"name": row.name, "task": row.task, "source_session_ids": row.source_session_ids}
    append_audit(db, "skill.delete", actor=actor, target=f"skill:{row.id}", details=details)
    db.delete(row)
    db.flush()
