"""The audit chain is signed with a key the database does not hold, and its length is
anchored outside the table (issue 11, item 7).

The hostile test: with write access to the database (triggers dropped), rewriting an entry
and recomputing the SHA-256 chain after it, or deleting the newest entries, verified as
intact, because anybody can recompute an unkeyed hash chain and nothing recorded how long it
was. The attacker here knows the published chain algorithm but not the key file.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat

import pytest
from sqlalchemy import select, text
from sqlalchemy.orm import Session

from server.db.audit import ensure_head
from server.db.models import AuditEntry, Base
from server.db.types import iso_z
from tests.server.server_testkit import LiveServer, session_body


@pytest.fixture
def audited(live: LiveServer) -> LiveServer:
    live.add_user("admin", "admin")
    live.add_user("ther-s", "therapist")
    client = live.as_user("ther-s")
    patient = client.post("/api/patients", json={"code": "SIG-1"}).json()["id"]
    sid = client.post("/api/sessions", json=session_body(patient)).json()["id"]
    client.post(f"/api/sessions/{sid}/start")
    client.post(f"/api/sessions/{sid}/stop")
    return live


def _unprotect(db: Session) -> None:
    """Drop the append-only triggers (the attacker has full database access)."""
    if db.get_bind().dialect.name == "sqlite":
        db.execute(text("DROP TRIGGER IF EXISTS audit_log_no_update"))
        db.execute(text("DROP TRIGGER IF EXISTS audit_log_no_delete"))
    else:
        db.execute(text("ALTER TABLE audit_log DISABLE TRIGGER USER"))


def _sha256_chain(prev: str, entry: AuditEntry, details: dict[str, object]) -> str:
    payload = json.dumps(
        [iso_z(entry.time), entry.actor_id, entry.actor, entry.action, entry.target, details],
        sort_keys=True,
        separators=(",", ":"),
        allow_nan=False,
    )
    return hashlib.sha256((prev + payload).encode()).hexdigest()


def _verify(live: LiveServer) -> dict[str, object]:
    answer = live.as_user("admin").get("/api/audit/verify")
    assert answer.status_code == 200, answer.text
    return dict(answer.json())


def test_an_untouched_signed_chain_verifies(audited: LiveServer) -> None:
    report = _verify(audited)
    assert report["intact"] is True, report
    entries = report["entries"]
    assert isinstance(entries, int)
    assert entries >= 6


def test_rewriting_an_entry_and_recomputing_the_chain_is_detected(audited: LiveServer) -> None:
    with audited.db() as db:
        _unprotect(db)
        rows = db.scalars(select(AuditEntry).order_by(AuditEntry.id)).all()
        victim = rows[2]
        prev = victim.prev_hash
        for row in rows[2:]:  # rewrite the victim, then re-link everything after it
            details: dict[str, object] = {"rewritten": True} if row.id == victim.id else row.details
            new_hash = _sha256_chain(prev, row, details)
            db.execute(
                text("UPDATE audit_log SET details = :d, prev_hash = :p, hash = :h WHERE id = :i"),
                {"d": json.dumps(details), "p": prev, "h": new_hash, "i": row.id},
            )
            prev = new_hash
        db.commit()
        victim_id = victim.id
    report = _verify(audited)
    assert report["intact"] is False
    assert report["first_bad_id"] == victim_id


def test_deleting_the_newest_entries_is_detected(audited: LiveServer) -> None:
    with audited.db() as db:
        _unprotect(db)
        newest = db.scalars(select(AuditEntry.id).order_by(AuditEntry.id.desc()).limit(2)).all()
        db.execute(text("DELETE FROM audit_log WHERE id >= :i"), {"i": min(newest)})
        db.commit()
    report = _verify(audited)  # its own log-in appends after the gap: it must not hide it
    assert report["intact"] is False, report
    assert "newest" in str(report["problem"])
    audited.login("ther-s")  # more entries later still do not heal the shortened chain
    assert _verify(audited)["intact"] is False


def test_the_key_lives_outside_the_database_owner_only(audited: LiveServer) -> None:
    data = audited.app.state.settings.data_dir
    key_file = data / "audit_key"
    assert stat.S_IMODE(os.stat(key_file).st_mode) == 0o600
    key = key_file.read_text().strip()
    with audited.db() as db:  # every row of every table, on SQLite and PostgreSQL alike
        tables = [t.name for t in Base.metadata.sorted_tables]
        rows = [repr(r) for t in tables for r in db.execute(text(f"SELECT * FROM {t}")).all()]
    assert rows
    assert not any(key in row for row in rows)


def test_a_chain_from_before_signing_verifies_and_signed_entries_continue_it(
    audited: LiveServer,
) -> None:
    """A database of an earlier version: plain SHA-256 links and no head record."""
    audited.as_user("admin")  # logged in before the upgrade is simulated
    with audited.db() as db:
        _unprotect(db)
        prev = "0" * 64
        for row in db.scalars(select(AuditEntry).order_by(AuditEntry.id)).all():
            legacy = _sha256_chain(prev, row, row.details)
            db.execute(
                text("UPDATE audit_log SET prev_hash = :p, hash = :h WHERE id = :i"),
                {"p": prev, "h": legacy, "i": row.id},
            )
            prev = legacy
        db.commit()
    (audited.app.state.settings.data_dir / "audit_head.json").unlink()
    assert _verify(audited)["problem"] == "the audit head record is missing"
    with audited.db() as db:
        assert ensure_head(db) is True  # what the first start-up of this version does
    assert _verify(audited)["intact"] is True  # the legacy chain as such
    audited.login("ther-s")  # a new, signed entry after the legacy ones
    report = _verify(audited)
    assert report["intact"] is True, report
    with audited.db() as db:
        _unprotect(db)
        first = db.scalars(select(AuditEntry).order_by(AuditEntry.id).limit(1)).one()
        forged = text("""UPDATE audit_log SET details = '{"forged": 1}' WHERE id = :i""")
        db.execute(forged, {"i": first.id})
        db.commit()
    assert _verify(audited)["first_bad_id"] == first.id  # legacy entries stay protected
