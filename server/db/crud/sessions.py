"""Therapy sessions: creation, lookup with access rules, status changes, progress."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from control.types import Method
from server.db.audit import append_audit
from server.db.crud.access import visible_sessions
from server.db.crud.incidents import IncidentDraft, add_incident
from server.db.crud.pagination import page
from server.db.jsonsafe import json_safe
from server.db.models import Episode, Patient, TherapySession, User
from server.db.types import utcnow
from server.sessions import reasons
from server.sessions.state_machine import (
    FINAL,
    LIVE,
    Status,
    Transition,
    next_status,
    transition_to,
)
from server.sessions.tasks import NAMED_TASKS
from server.vocabulary import Pace

CUSTOM_TASKS = "custom"  # the session-list filter value for any custom polygon


class SessionNotFoundError(LookupError):
    """No session with this id."""


@dataclass(frozen=True)
class SessionSpec:
    """Validated fields of a new session (built by the API layer from ``SessionCreate``)."""

    task: Any
    task_key: str
    method: Method
    stage: int
    patient_side: dict[str, Any]
    therapist_side: dict[str, Any]
    skill_id: int | None
    iterations: int
    episodes: int
    pace: Pace
    seeds: dict[str, Any]
    parameters: dict[str, Any]


def create_session(
    db: Session, patient: Patient, therapist: User, spec: SessionSpec
) -> TherapySession:
    """Add a ``created`` session for ``patient`` (flushes; the caller commits)."""
    row = TherapySession(
        patient_id=patient.id,
        therapist_id=therapist.id,
        task=json_safe(spec.task),
        task_key=spec.task_key,
        method=spec.method,
        stage=spec.stage,
        patient_side=json_safe(spec.patient_side),
        therapist_side=json_safe(spec.therapist_side),
        skill_id=spec.skill_id,
        iterations=spec.iterations,
        episodes=spec.episodes,
        pace=spec.pace,
        seeds=json_safe(spec.seeds),
        parameters=json_safe(spec.parameters),
        status=Status.CREATED.value,
    )
    db.add(row)
    db.flush()
    db.refresh(row)
    return row


def get_session(db: Session, session_id: int, *, for_update: bool = False) -> TherapySession:
    """A session by id, without access checks (session manager). Raises if unknown."""
    query = select(TherapySession).where(TherapySession.id == session_id)
    if for_update:
        query = query.with_for_update(of=TherapySession)
    row = db.scalar(query)
    if row is None:
        raise SessionNotFoundError(f"no session {session_id}")
    return row


def get_visible_session(
    db: Session, session_id: int, viewer: User, *, for_update: bool = False
) -> TherapySession | None:
    """The session if ``viewer`` may see it; ``None`` for unknown and foreign ids alike."""
    query = visible_sessions(viewer).where(TherapySession.id == session_id)
    if for_update:
        query = query.with_for_update(of=TherapySession)
    return db.scalar(query)


def list_visible_sessions(
    db: Session,
    viewer: User,
    *,
    limit: int,
    offset: int,
    status: str | None = None,
    patient_id: int | None = None,
    task: str | None = None,
) -> tuple[Sequence[TherapySession], int]:
    """Visible sessions, newest first; ``task`` is a named task or ``"custom"`` (any polygon)."""
    query = visible_sessions(viewer)
    if status is not None:
        query = query.where(TherapySession.status == Status(status).value)  # a plain str
    if patient_id is not None:
        query = query.where(TherapySession.patient_id == patient_id)
    if task == CUSTOM_TASKS:
        query = query.where(TherapySession.task_key.not_in(NAMED_TASKS))
    elif task is not None:
        query = query.where(TherapySession.task_key == task)
    return page(db, query, limit=limit, offset=offset, order_by=TherapySession.id.desc())


def sessions_of_patient(db: Session, patient_id: int) -> Sequence[TherapySession]:
    """Every session of one record (the caller has checked visibility), oldest first."""
    query = select(TherapySession).where(TherapySession.patient_id == patient_id)
    return db.scalars(query.order_by(TherapySession.id)).all()


def previous_session(db: Session, row: TherapySession) -> TherapySession | None:
    """The patient's newest earlier session of the same task that stored complete
    repetitions (one whose every repetition was cut short has no numbers to compare)."""
    has_episodes = (
        select(Episode.id)
        .where(Episode.session_id == TherapySession.id, Episode.partial.is_(False))
        .exists()
    )
    query = (
        select(TherapySession)
        .where(
            TherapySession.patient_id == row.patient_id,
            TherapySession.task_key == row.task_key,
            TherapySession.id < row.id,
            has_episodes,
        )
        .order_by(TherapySession.id.desc())
        .limit(1)
    )
    return db.scalar(query)


def apply_transition(
    db: Session,
    row: TherapySession,
    transition: Transition,
    *,
    actor: User | None = None,
    reason: str | None = None,
    details: dict[str, Any] | None = None,
    reason_code: str | None = None,
) -> TherapySession:
    """Move ``row`` through ``transition`` (state machine), stamp times, audit (no commit).

    ``reason`` is for people, ``reason_code`` its stable code (``server.sessions.reasons``).
    """
    old = Status(row.status)
    new = next_status(old, transition)
    now = utcnow()
    row.status = new.value
    row.status_reason = reason[:500] if reason else None
    row.status_reason_code = reason_code
    if new == Status.RUNNING and row.started_at is None:
        row.started_at = now
    if new in FINAL:
        row.ended_at = now
    audit_details = {"from": old.value, "to": new.value, **(details or {})}
    if reason:
        audit_details["reason"] = reason
    if reason_code:
        audit_details["reason_code"] = reason_code
    append_audit(
        db,
        f"session.{transition.value}",
        actor=actor,
        target=f"session:{row.id}",
        details=audit_details,
    )
    db.flush()
    return row


def set_session_status(
    db: Session,
    session_id: int,
    status: Status | str,
    *,
    reason: str | None = None,
    actor: User | None = None,
    reason_code: str | None = None,
    incident: IncidentDraft | None = None,
) -> TherapySession:
    """Runner-side status report (e.g. ``completed``, ``faulted``), with the incident that
    caused it, if any, in the same transaction; commits.

    Raises ``IllegalTransitionError`` when the state machine does not lead there from the
    current status, and ``SessionNotFoundError`` for an unknown id.
    """
    row = get_session(db, session_id, for_update=True)
    move = transition_to(row.status, status)
    apply_transition(db, row, move, actor=actor, reason=reason, reason_code=reason_code)
    if incident is not None:
        add_incident(db, session_id, incident)
    db.commit()
    return row


def update_progress(
    db: Session,
    session_id: int,
    *,
    iteration: int,
    episode: int,
    overrun_count: int | None = None,
) -> TherapySession:
    """Record the iteration/episode now running (0-based) and the overrun count; commits."""
    row = get_session(db, session_id, for_update=True)
    row.current_iteration = iteration
    row.current_episode = episode
    if overrun_count is not None:
        row.overrun_count = overrun_count
    db.commit()
    return row


def update_parameters(
    db: Session, row: TherapySession, parameters: dict[str, Any], actor: User
) -> TherapySession:
    """Replace the session parameters and audit old and new values (no commit)."""
    old = dict(row.parameters)
    row.parameters = json_safe(parameters)
    append_audit(
        db,
        "session.parameters",
        actor=actor,
        target=f"session:{row.id}",
        details={"old": old, "new": row.parameters},
    )
    db.flush()
    return row


def mark_running_sessions_interrupted(db: Session) -> list[int]:
    """At start-up: sessions left running/paused by a crash become ``interrupted``; commits."""
    live = [s.value for s in LIVE]
    rows = db.scalars(
        select(TherapySession).where(TherapySession.status.in_(live)).order_by(TherapySession.id)
    ).all()
    reason = reasons.SERVER_RESTARTED
    for row in rows:
        was = row.status
        message = f"The server restarted while the session was {was}. {reason.message}"
        apply_transition(db, row, Transition.INTERRUPT, reason=message, reason_code=reason.code)
        draft = IncidentDraft(
            "interrupted",
            reason.code,
            message,
            iteration=row.current_iteration,
            episode=row.current_episode,
        )
        add_incident(db, row.id, draft)
    db.commit()
    return [row.id for row in rows]


def completed_sessions_for_task(
    db: Session,
    viewer: User,
    task_key: str,
    *,
    method: str = "proposed",
    session_ids: Sequence[int] | None = None,
) -> Sequence[TherapySession]:
    """Completed sessions of one task and method that ``viewer`` may see, oldest first."""
    query = visible_sessions(viewer).where(
        TherapySession.task_key == task_key,
        TherapySession.method == method,
        TherapySession.status == Status.COMPLETED.value,
    )
    if session_ids is not None:
        query = query.where(TherapySession.id.in_(list(session_ids)))
    return db.scalars(query.order_by(TherapySession.id)).unique().all()
