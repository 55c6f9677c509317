"""Liveness and readiness (no authentication)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from server import __version__
from server.db.migrate import current_revision, head_revision
from server.db.types import utcnow
from server.schemas.system import HealthPublic, ReadyPublic

router = APIRouter(tags=["health"])


@router.get("/api/health")
def health() -> HealthPublic:
    """200 while the process serves requests."""
    return HealthPublic(status="ok", version=__version__, time=utcnow())


@router.get("/api/ready", responses={503: {"model": ReadyPublic}})
def ready(request: Request, response: Response) -> ReadyPublic:
    """200 when the database answers and is at the newest migration; else 503."""
    head = head_revision()
    try:
        with request.app.state.engine.connect() as connection:
            connection.execute(text("SELECT 1"))
            current = current_revision(connection)
    except SQLAlchemyError:
        response.status_code = 503
        return ReadyPublic(
            status="not ready", database="unreachable", migration_current=None, migration_head=head
        )
    is_ready = current == head
    if not is_ready:
        response.status_code = 503
    return ReadyPublic(
        status="ready" if is_ready else "not ready",
        database="ok",
        migration_current=current,
        migration_head=head,
    )
