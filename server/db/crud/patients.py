"""Patient records (pseudonymous codes, one owning therapist)."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.crud.access import visible_patients
from server.db.crud.pagination import page
from server.db.models import Patient, User


class PatientConflictError(Exception):
    """The code is taken, or the patient account is already linked to a record."""


def create_patient(db: Session, code: str, therapist: User, user: User | None = None) -> Patient:
    """Add a record owned by ``therapist``, optionally linked to a patient account."""
    patient = Patient(code=code, therapist_id=therapist.id, user_id=user.id if user else None)
    try:
        with db.begin_nested():
            db.add(patient)
    except IntegrityError:
        raise PatientConflictError(
            f"you already have a patient with code {code!r}, or the account is already linked"
        ) from None
    return patient


def code_in_use(db: Session, therapist: User, code: str) -> bool:
    """True when ``therapist`` already has a record with ``code``."""
    query = select(Patient.id).where(Patient.therapist_id == therapist.id, Patient.code == code)
    return db.scalar(query) is not None


def account_linked(db: Session, account: User) -> bool:
    """True when a patient record is already linked to ``account``."""
    return db.scalar(select(Patient.id).where(Patient.user_id == account.id)) is not None


def get_visible_patient(db: Session, patient_id: int, viewer: User) -> Patient | None:
    """The record if ``viewer`` may see it; ``None`` for unknown and foreign ids alike."""
    return db.scalar(visible_patients(viewer).where(Patient.id == patient_id))


def list_visible_patients(
    db: Session, viewer: User, *, limit: int, offset: int
) -> tuple[Sequence[Patient], int]:
    return page(db, visible_patients(viewer), limit=limit, offset=offset, order_by=Patient.id)


def patient_ids_of_user(db: Session, user: User) -> list[int]:
    """The patient records linked to a patient account (at most one today)."""
    return (
        [p.id for p in db.scalars(visible_patients(user)).all()] if user.role == "patient" else []
    )
