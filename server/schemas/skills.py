"""Skill-model schemas."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import Field

from server.schemas.common import Id, PagePublic, PublicModel, StrictModel
from server.schemas.sessions import TaskPublic, TaskSpec

SkillName = Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[^\x00-\x1f\x7f]+$")]


class SkillCreate(StrictModel):
    """Fit a skill model from your completed ``proposed`` sessions of ``task``.

    ``session_ids`` restricts the data to those sessions (all must qualify).
    """

    task: TaskSpec
    session_ids: Annotated[list[Id], Field(min_length=1, max_length=200)] | None = None
    name: SkillName | None = None


class SkillUpdate(StrictModel):
    """Rename a skill model (``null``: unnamed)."""

    name: SkillName | None


class SkillPublic(PublicModel):
    id: int
    owner_id: int
    name: str | None
    task: str | TaskPublic
    source_session_ids: list[int]
    model: dict[str, Any]
    created_at: datetime


class SkillsPublic(PagePublic):
    items: list[SkillPublic]
