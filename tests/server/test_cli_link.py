"""``telerehab users link``: the command-line way an admin links a patient account to a
record (the API way is ``POST /api/users/{id}/link-patient``)."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from server.cli import main
from server.db.audit import append_audit
from server.db.audit_key import signer_for
from server.db.crud.patients import create_patient
from server.db.crud.users import create_user
from server.db.engine import make_engine, make_session_factory
from server.db.migrate import upgrade_to_head
from server.db.models import AuditEntry, Patient


@pytest.fixture
def record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> int:
    """A database with therapist 'ther', patient account 'pat' and record 'p-1'."""
    monkeypatch.setenv("TELEREHAB_DATA_DIR", str(tmp_path))
    monkeypatch.delenv("TELEREHAB_DATABASE_URL", raising=False)
    engine = make_engine(f"sqlite:///{tmp_path / 'telerehab.db'}")
    upgrade_to_head(engine)
    with make_session_factory(engine, signer_for(tmp_path, None))() as db:
        therapist = create_user(db, "ther", "therapist", "x")
        create_user(db, "pat", "patient", "x")
        patient = create_patient(db, "p-1", therapist)
        append_audit(db, "patient.create", target=f"patient:{patient.id}")
        db.commit()
        patient_id = patient.id
    engine.dispose()
    return patient_id


def _linked_user_ids(tmp_path: Path) -> tuple[list[int | None], list[dict[str, object]]]:
    """Each record's linked account, and the details of every ``patient.link`` audit entry."""
    engine = make_engine(f"sqlite:///{tmp_path / 'telerehab.db'}")
    with make_session_factory(engine, signer_for(tmp_path, None))() as db:
        ids = list(db.scalars(select(Patient.user_id)))
        links = db.scalars(select(AuditEntry).where(AuditEntry.action == "patient.link")).all()
        details = [entry.details for entry in links]
    engine.dispose()
    return ids, details


def test_users_link_attaches_a_patient_account_once(
    record: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["users", "link", "--username", "pat", "--patient-id", str(record)]) == 0
    assert "linked 'pat'" in capsys.readouterr().out
    assert _linked_user_ids(tmp_path) == ([2], [{"user_id": 2, "how": "cli"}])
    assert main(["users", "link", "--username", "pat", "--patient-id", str(record)]) == 2
    assert "already has a log-in" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("username", "patient_id", "message"),
    [("ther", "1", "no patient account 'ther'"), ("pat", "99", "no patient record 99")],
)
def test_users_link_explains_what_would_work(
    record: int,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    username: str,
    patient_id: str,
    message: str,
) -> None:
    assert main(["users", "link", "--username", username, "--patient-id", patient_id]) == 2
    assert message in capsys.readouterr().err
    assert _linked_user_ids(tmp_path) == ([None], [])
