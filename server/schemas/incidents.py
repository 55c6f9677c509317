"""Incident schemas: ``GET /api/sessions/{id}/incidents`` and the session's newest incident.

``actor`` is the account id of the person who acted (null for ``system`` and ``worker``),
``actor_name`` that account's username, ``actor_role`` their role or ``system`` /
``worker``. ``at`` and ``ended_at`` are wall times (UTC); ``session_time`` is the control
worker's sample time then, in seconds into the episode ``episode`` of iteration
``iteration`` (0-based indices, as everywhere in the REST API; all three null when no
worker was live).
``duration`` [s] is set for events that last (a safety limit engaged, a link loss).
"""

from __future__ import annotations

from datetime import datetime

from server.schemas.common import PublicModel
from server.vocabulary import ActorRole, IncidentKind


class IncidentPublic(PublicModel):
    """One incident of a session."""

    id: int
    kind: IncidentKind
    actor: int | None
    actor_name: str | None
    actor_role: ActorRole
    at: datetime
    session_time: float | None
    iteration: int | None
    episode: int | None
    reason_code: str
    message: str
    ended_at: datetime | None
    duration: float | None


class IncidentsPublic(PublicModel):
    """A session's incidents, oldest first."""

    items: list[IncidentPublic]
    count: int
