"""Account, log-in and token schemas."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import Field

from server.schemas.common import NAME_PATTERN, PagePublic, PublicModel, StrictModel
from server.vocabulary import Role

Username = Annotated[str, Field(pattern=NAME_PATTERN, description="3-64 of A-Z a-z 0-9 . _ -")]
Password = Annotated[str, Field(min_length=8, max_length=256)]


class UserCreate(StrictModel):
    username: Username
    role: Role
    password: Password


class PasswordChange(StrictModel):
    """Your own new password; the current one proves it is you."""

    current_password: Annotated[str, Field(min_length=1, max_length=1024)]
    new_password: Password


class PasswordReset(StrictModel):
    """An admin sets a new password for an account."""

    new_password: Password


class UserPublic(PublicModel):
    id: int
    username: str
    role: Role
    active: bool
    created_at: datetime


class UsersPublic(PagePublic):
    items: list[UserPublic]


class MePublic(UserPublic):
    """The logged-in account; ``patient_ids`` lists a patient account's linked records."""

    patient_ids: list[int]


class TokenPublic(PublicModel):
    access_token: str
    token_type: Literal["bearer"] = "bearer"
    expires_in: int = Field(description="token lifetime [s]")
