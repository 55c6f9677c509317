"""Who may see what: the visibility rules as query filters (one place, used everywhere).

* therapist: patients they own, and those patients' sessions; skill models they own
* patient: the patient record linked to their account, and its sessions
* admin: no clinical data (accounts and the audit log only)
"""

from __future__ import annotations

from sqlalchemy import ColumnElement, Select, false, select

from server.db.models import Patient, SkillModel, TherapySession, User


def patient_filter(viewer: User) -> ColumnElement[bool]:
    """SQL condition on ``Patient`` rows visible to ``viewer``."""
    if viewer.role == "therapist":
        return Patient.therapist_id == viewer.id
    if viewer.role == "patient":
        return Patient.user_id == viewer.id
    return false()


def visible_patients(viewer: User) -> Select[Patient]:
    return select(Patient).where(patient_filter(viewer))


def visible_sessions(viewer: User) -> Select[TherapySession]:
    return (
        select(TherapySession)
        .join(Patient, TherapySession.patient_id == Patient.id)
        .where(patient_filter(viewer))
    )


def visible_skills(viewer: User) -> Select[SkillModel]:
    if viewer.role != "therapist":
        return select(SkillModel).where(false())
    return select(SkillModel).where(SkillModel.owner_id == viewer.id)
