"""Health, readiness and audit-log schemas."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from server.schemas.common import PagePublic, PublicModel


class HealthPublic(PublicModel):
    status: Literal["ok"]
    version: str
    time: datetime


class ReadyPublic(PublicModel):
    status: Literal["ready", "not ready"]
    database: Literal["ok", "unreachable"]
    migration_current: str | None
    migration_head: str | None


class AuditEntryPublic(PublicModel):
    id: int
    time: datetime
    actor_id: int | None
    actor: str | None
    action: str
    target: str | None
    details: dict[str, Any]
    hash: str


class AuditPublic(PagePublic):
    items: list[AuditEntryPublic]


class AuditVerifyPublic(PublicModel):
    """``intact`` is false when an entry was changed or removed (``first_bad_id``), the
    newest entries were deleted, or the head record is missing or forged (``problem``)."""

    intact: bool
    entries: int
    first_bad_id: int | None
    problem: str | None = None
