"""The "Safety events" of a session report, from incident records.

:func:`safety_events` takes incident records in the shape of the incidents API
(``GET /api/sessions/{id}/incidents`` items: ``id, kind, actor, actor_role, at,
session_time, iteration, episode, reason_code, message, ended_at, duration``). Until that
API is part of this service, :func:`lifecycle_incidents` builds such records from the
session's lifecycle audit entries (pause, stop, e-stop, fault, interrupt), which already
say who and when; they carry no block/repetition or reason code (``None``), and a pause ends
at whatever comes next (resume, stop, e-stop, ...). When the incident store arrives, pass
its items instead: nothing else in the report changes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from server.db.models import AuditEntry

LIFECYCLE_KINDS = {
    "session.pause": "pause",
    "session.stop": "stop",
    "session.estop": "estop",
    "session.fault": "fault",
    "session.interrupt": "interrupt",
}
KIND_TEXT = {
    "pause": "paused",
    "stop": "stopped",
    "estop": "EMERGENCY STOP",
    "fault": "fault (stopped by the system)",
    "interrupt": "interrupted (server restart)",
}
ENDS_PAUSE = "session.resume"


@dataclass(frozen=True)
class SafetyEvent:
    """One row of the report's safety section (``iteration``/``episode`` as stored)."""

    kind: str
    what: str  # plain words for the kind
    who: str  # "ther (therapist)", or "system"
    at: datetime
    session_time: float | None  # [s] since the session started
    iteration: int | None
    episode: int | None
    reason: str | None
    ended_at: datetime | None
    duration: float | None  # [s] e.g. how long a pause lasted


def _who(actor: str | None, role: str | None) -> str:
    if actor is None:
        return "system"
    return f"{actor} ({role})" if role else actor


def _reason(incident: Mapping[str, Any]) -> str | None:
    parts = [str(p) for p in (incident.get("reason_code"), incident.get("message")) if p]
    return ": ".join(parts) or None


def safety_events(incidents: Sequence[Mapping[str, Any]]) -> list[SafetyEvent]:
    """Report rows, oldest first, from incident records (the incidents API shape)."""
    rows = [
        SafetyEvent(
            kind=str(i["kind"]),
            what=KIND_TEXT.get(str(i["kind"]), str(i["kind"]).replace("_", " ")),
            who=_who(i.get("actor"), i.get("actor_role")),
            at=i["at"],
            session_time=i.get("session_time"),
            iteration=i.get("iteration"),
            episode=i.get("episode"),
            reason=_reason(i),
            ended_at=i.get("ended_at"),
            duration=i.get("duration"),
        )
        for i in incidents
    ]
    return sorted(rows, key=lambda r: r.at)


def _incident(
    entry: AuditEntry, roles: Mapping[int, str], started_at: datetime | None
) -> dict[str, Any]:
    since = (entry.time - started_at).total_seconds() if started_at else None
    return {
        "id": entry.id,
        "kind": LIFECYCLE_KINDS[entry.action],
        "actor": entry.actor,
        "actor_role": roles.get(entry.actor_id) if entry.actor_id is not None else None,
        "at": entry.time,
        "session_time": since if since is not None and since >= 0 else None,
        "iteration": None,
        "episode": None,
        "reason_code": None,
        "message": entry.details.get("reason"),
        "ended_at": None,
        "duration": None,
    }


def _close(pause: dict[str, Any] | None, at: datetime) -> None:
    if pause is not None:
        pause["ended_at"] = at
        pause["duration"] = (at - pause["at"]).total_seconds()


def lifecycle_incidents(
    entries: Sequence[AuditEntry], roles: Mapping[int, str], started_at: datetime | None
) -> list[dict[str, Any]]:
    """Incident records from a session's audit entries (oldest first); a pause ends at the
    next resume, stop, e-stop, fault or interrupt (or stays open)."""
    incidents: list[dict[str, Any]] = []
    open_pause: dict[str, Any] | None = None
    for entry in sorted(entries, key=lambda e: e.id):
        if entry.action != ENDS_PAUSE and entry.action not in LIFECYCLE_KINDS:
            continue
        _close(open_pause, entry.time)
        open_pause = None
        if entry.action in LIFECYCLE_KINDS:
            incidents.append(_incident(entry, roles, started_at))
            open_pause = incidents[-1] if entry.action == "session.pause" else None
    return incidents
