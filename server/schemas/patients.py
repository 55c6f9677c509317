"""Patient-record schemas (pseudonymous codes only: never store names here)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import Field

from server.schemas.common import CODE_PATTERN, PagePublic, PublicModel, StrictModel
from server.schemas.users import Username


class PatientCreate(StrictModel):
    """``username`` links an existing patient-role account to the new record."""

    code: Annotated[str, Field(pattern=CODE_PATTERN, description="pseudonymous code, e.g. p-0042")]
    username: Username | None = None


class PatientPublic(PublicModel):
    id: int
    code: str
    therapist_id: int
    user_id: int | None
    username: str | None
    created_at: datetime


class PatientsPublic(PagePublic):
    items: list[PatientPublic]
