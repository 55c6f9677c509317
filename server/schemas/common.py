"""Shared schema pieces: base models, the error shape, id and paging parameters."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query
from pydantic import BaseModel, ConfigDict, Field

MAX_ID = 2**31 - 1
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{2,63}$"
CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9.-]{0,63}$"  # also a valid FHIR resource id

IdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="numeric id")]
IndexPath = Annotated[int, Path(ge=0, le=10_000, description="0-based index")]
Limit = Annotated[int, Query(ge=1, le=200, description="page size")]
Offset = Annotated[int, Query(ge=0, le=MAX_ID, description="items to skip")]
Id = Annotated[int, Field(ge=1, le=MAX_ID)]


class StrictModel(BaseModel):
    """Request bodies: unknown fields, NaN/inf and type coercion ("5" for 5) are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class PublicModel(BaseModel):
    """Response bodies, built from ORM rows or dicts."""

    model_config = ConfigDict(from_attributes=True)


class ErrorItem(BaseModel):
    """One problem with the request: where (``loc``, e.g. ``["body", "username"]``), the field
    as people name it (``field``: ``loc`` without the request part, dotted, e.g. ``username``
    or ``parameters.input_ttl``; empty for the whole request), what (``msg``), which kind
    (``type``)."""

    loc: list[str | int]
    field: str
    msg: str
    type: str


class ErrorPublic(BaseModel):
    """Every 4xx/5xx answer has this shape."""

    detail: str
    errors: list[ErrorItem] | None = None
    allowed_actions: list[str] | None = None


class PagePublic(PublicModel):
    """Fields shared by every list answer."""

    total: int
    limit: int
    offset: int


ERROR_RESPONSES: dict[int | str, dict[str, object]] = {
    code: {"model": ErrorPublic, "description": text}
    for code, text in (
        (401, "not logged in, or the token is invalid or expired"),
        (403, "logged in, but the role may not do this"),
        (404, "no such resource, or not visible to you (the two are indistinguishable)"),
        (409, "conflicts with the current state (e.g. an illegal session transition)"),
        (422, "the request is invalid; ``errors`` names each field"),
    )
}
