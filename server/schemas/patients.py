"""Patient-record schemas (pseudonymous codes only: never store names here).

A record's own log-in is created from the record (``PatientAccountCreated``: the server picks
the username and a first password, so the answer never depends on which usernames exist), or
an existing patient account is linked by an invitation the patient accepts
(``InvitationCreated`` -> ``InvitationAccept``), or by an admin (``PatientLinkCreate``).
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import Field

from server.schemas.common import CODE_PATTERN, Id, PagePublic, PublicModel, StrictModel
from server.schemas.sessions import TaskPublic
from server.vocabulary import AffectedSide

Notes = Annotated[
    str,
    Field(
        max_length=20_000,
        pattern=r"^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f]*$",
        description="free text; visible to the patient on their own record",
    ),
]
INVITATION_PATTERN = r"^[A-Za-z0-9]{4}-?[A-Za-z0-9]{4}-?[A-Za-z0-9]{4}$"


class PatientCreate(StrictModel):
    """A new record you own; give it a log-in afterwards from the record."""

    code: Annotated[str, Field(pattern=CODE_PATTERN, description="pseudonymous code, e.g. p-0042")]
    affected_side: AffectedSide | None = None
    notes: Notes = ""


class PatientUpdate(StrictModel):
    """Fields to change; omitted fields stay as they are (``affected_side: null`` clears it)."""

    affected_side: AffectedSide | None = None
    notes: Notes = ""


class PatientPublic(PublicModel):
    id: int
    code: str
    therapist_id: int
    affected_side: AffectedSide | None
    notes: str
    notes_updated_at: datetime | None
    notes_updated_by: str | None = Field(description="username of the last editor of the notes")
    archived: bool
    archived_at: datetime | None
    user_id: int | None = Field(description="the patient's own log-in, if any")
    username: str | None
    account_active: bool | None = Field(description="null when the record has no log-in")
    created_at: datetime


class PatientsPublic(PagePublic):
    items: list[PatientPublic]


class PatientCredentialsPublic(PublicModel):
    """A patient log-in's username and a new password; the password is shown only once."""

    username: str
    password: str = Field(description="hand it to the patient; it is not stored in clear")
    patient: PatientPublic


class InvitationCreated(PublicModel):
    """A one-time code for the patient to enter after logging in to their own account."""

    code: str = Field(description="shown only once; the server keeps only its SHA-256")
    expires_at: datetime
    patient_id: int


class InvitationAccept(StrictModel):
    code: Annotated[str, Field(pattern=INVITATION_PATTERN, description="e.g. ABCD-EFGH-JKLM")]


class PatientLinkCreate(StrictModel):
    """Admin: link this patient account to a record (the record's therapist gave its id)."""

    patient_id: Id


class PatientLinkPublic(PublicModel):
    user_id: int
    patient_id: int


class SessionProgressPublic(PublicModel):
    """One session's means over its complete repetitions (episodes).

    Units: ``assistance`` = M1, the robot's mean corrective force [N] (lower is better);
    ``smoothness`` = M2, SPARC [1] (higher, i.e. closer to 0, is smoother); ``corner_error``
    = key-point error [m]; ``interventions`` = therapist interventions summed over the
    session's repetitions [1].
    """

    session_id: int
    date: datetime = Field(description="when the session started (created, if never started)")
    status: str
    method: str
    repetitions: int = Field(description="complete repetitions (episodes), those in the means")
    cut_short: int = Field(description="repetitions a stop or e-stop cut short (in no mean)")
    assistance: float | None
    smoothness: float | None
    corner_error: float | None
    interventions: float | None


class TaskProgressPublic(PublicModel):
    task: str | TaskPublic
    task_key: str
    label: str = Field(description="e.g. 'triangle' or 'custom polygon (4 corners, 10 s)'")
    sessions: list[SessionProgressPublic] = Field(description="oldest first")


class PatientProgressPublic(PublicModel):
    """Progress across sessions, one series per task (sessions without stored repetitions
    are listed with null metrics)."""

    patient_id: int
    tasks: list[TaskProgressPublic]
