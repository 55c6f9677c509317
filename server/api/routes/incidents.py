"""``GET /api/sessions/{id}/incidents``: everything that interrupted or limited a session."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import DbDep, VisibleSession
from server.api.public import incident_public
from server.db.crud.incidents import list_incidents
from server.schemas.common import ERROR_RESPONSES
from server.schemas.incidents import IncidentsPublic

router = APIRouter(tags=["session data"], responses=ERROR_RESPONSES)


@router.get("/api/sessions/{session_id}/incidents")
def incidents(row: VisibleSession, db: DbDep) -> IncidentsPublic:
    """Pauses, resumes, stops, e-stops (the patient's "Stop now" too), faults, safety-limit
    events, interruptions and link losses of the session, oldest first: who or what, when
    (wall and worker time), where (iteration, episode) and why (reason code and message)."""
    items = [incident_public(i) for i in list_incidents(db, row.id)]
    return IncidentsPublic(items=items, count=len(items))
