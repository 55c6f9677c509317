"""Limit/offset pages with a total count."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

T = TypeVar("T")


def page(
    db: Session, query: Select[T], *, limit: int, offset: int, order_by: Any
) -> tuple[Sequence[T], int]:
    """One page of ``query`` ordered by ``order_by``, and the number of all matching rows."""
    total = db.scalar(select(func.count()).select_from(query.order_by(None).subquery()))
    rows = db.scalars(query.order_by(order_by).limit(limit).offset(offset)).unique().all()
    return rows, int(total or 0)
