"""Invitations: how an existing patient account gets linked to a record without anyone
claiming it. The therapist makes a one-time code for one record; the patient, logged in to
their own account, enters it. Only the code's SHA-256 is stored."""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.credentials import invitation_code, invitation_digest
from server.db.audit import append_audit
from server.db.models import Patient, PatientInvitation, User
from server.db.types import utcnow

INVITATION_LIFETIME = timedelta(days=7)


def create_invitation(
    db: Session, patient: Patient, therapist: User, *, now: datetime | None = None
) -> tuple[PatientInvitation, str]:
    """A new code for ``patient`` (older open codes of that record are revoked); audited.

    Returns the row and the clear-text code, which is not stored anywhere.
    """
    now = now or utcnow()
    db.execute(
        update(PatientInvitation)
        .where(
            PatientInvitation.patient_id == patient.id,
            PatientInvitation.accepted_at.is_(None),
            PatientInvitation.revoked_at.is_(None),
        )
        .values(revoked_at=now)
    )
    code = invitation_code()
    row = PatientInvitation(
        patient_id=patient.id,
        code_sha256=invitation_digest(code),
        created_by_id=therapist.id,
        created_at=now,
        expires_at=now + INVITATION_LIFETIME,
    )
    db.add(row)
    db.flush()
    append_audit(
        db,
        "patient.invite",
        actor=therapist,
        target=f"patient:{patient.id}",
        details={"invitation_id": row.id, "expires_at": row.expires_at.isoformat()},
    )
    return row, code


def open_invitation(
    db: Session, code: str, *, now: datetime | None = None
) -> PatientInvitation | None:
    """The unused, unexpired, unrevoked invitation with this code (locked), or ``None``."""
    now = now or utcnow()
    query = (
        select(PatientInvitation)
        .where(
            PatientInvitation.code_sha256 == invitation_digest(code),
            PatientInvitation.accepted_at.is_(None),
            PatientInvitation.revoked_at.is_(None),
            PatientInvitation.expires_at > now,
        )
        .with_for_update()
    )
    return db.scalar(query)


def mark_accepted(db: Session, invitation: PatientInvitation, account: User) -> None:
    invitation.accepted_at = utcnow()
    invitation.accepted_by_id = account.id
    db.flush()
