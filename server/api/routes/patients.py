"""Patient records: therapists create and see their own; a patient sees their linked record."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import ClinicalUser, DbDep, TherapistUser
from server.api.errors import ApiError, field_error, not_found
from server.api.public import patient_public
from server.db.audit import append_audit
from server.db.crud.patients import (
    PatientConflictError,
    account_linked,
    code_in_use,
    create_patient,
    get_visible_patient,
    list_visible_patients,
)
from server.db.crud.users import get_user_by_username
from server.db.models import User
from server.schemas.common import ERROR_RESPONSES, IdPath, Limit, Offset
from server.schemas.patients import PatientCreate, PatientPublic, PatientsPublic

router = APIRouter(tags=["patients"], responses=ERROR_RESPONSES)


UNLINKABLE = "no active, unlinked patient account with this username"


def _linkable_account(db: DbDep, username: str) -> User:
    account = get_user_by_username(db, username)
    # one message for unknown, wrong-role, inactive and already-linked accounts alike
    if account is None or account.role != "patient" or not account.active:
        raise field_error(422, ("body", "username"), UNLINKABLE)
    if account_linked(db, account):
        raise field_error(422, ("body", "username"), UNLINKABLE)
    return account


@router.post("/api/patients", status_code=201)
def add_patient(body: PatientCreate, therapist: TherapistUser, db: DbDep) -> PatientPublic:
    """Create a record you own; ``username`` links an existing patient account to it."""
    if code_in_use(db, therapist, body.code):
        raise ApiError(
            409, f"you already have a patient with code {body.code!r}; choose another code"
        )
    account = _linkable_account(db, body.username) if body.username is not None else None
    try:
        patient = create_patient(db, body.code, therapist, account)
    except PatientConflictError as exc:  # lost a race with a concurrent request
        raise ApiError(409, f"{exc}; try again") from None
    append_audit(
        db,
        "patient.create",
        actor=therapist,
        target=f"patient:{patient.id}",
        details={"code": patient.code, "linked_user_id": patient.user_id},
    )
    db.commit()
    db.refresh(patient)
    return patient_public(patient)


@router.get("/api/patients")
def patients(
    user: ClinicalUser, db: DbDep, limit: Limit = 50, offset: Offset = 0
) -> PatientsPublic:
    """Your patients (therapist) or your own record (patient)."""
    rows, total = list_visible_patients(db, user, limit=limit, offset=offset)
    return PatientsPublic(
        items=[patient_public(r) for r in rows], total=total, limit=limit, offset=offset
    )


@router.get("/api/patients/{patient_id}")
def patient(patient_id: IdPath, user: ClinicalUser, db: DbDep) -> PatientPublic:
    row = get_visible_patient(db, patient_id, user)
    if row is None:
        raise not_found("patient", "list yours with GET /api/patients")
    return patient_public(row)
