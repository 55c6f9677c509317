"""The ``telerehab serve`` and ``telerehab users`` commands (no uvicorn started here)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from sqlalchemy import func, select

from server.cli import main
from server.db.audit_key import signer_for
from server.db.engine import make_engine, make_session_factory
from server.db.migrate import upgrade_to_head
from server.db.models import Patient, User
from server.demo import LOGINS_FILE, ensure_demo_accounts
from server.security import PasswordService


@pytest.fixture(autouse=True)
def _cheap_hashing(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("TELEREHAB_ARGON2_TIME_COST", "1")
    monkeypatch.setenv("TELEREHAB_ARGON2_MEMORY_COST", "1024")
    monkeypatch.setenv("TELEREHAB_ARGON2_PARALLELISM", "1")
    monkeypatch.setenv("TELEREHAB_DATA_DIR", str(tmp_path))
    monkeypatch.delenv("TELEREHAB_DATABASE_URL", raising=False)


def _users(tmp_path: Path) -> list[tuple[str, str]]:
    engine = make_engine(f"sqlite:///{tmp_path / 'telerehab.db'}")
    with make_session_factory(engine)() as db:
        rows: list[tuple[str, str]] = [
            (u.username, u.role) for u in db.scalars(select(User).order_by(User.id))
        ]
    engine.dispose()
    return rows


def test_users_add_reads_the_password_from_stdin(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
    code = main(["users", "add", "--username", "dr-who", "--role", "therapist", "--password-stdin"])
    assert code == 0
    assert "created therapist 'dr-who'" in capsys.readouterr().out
    assert _users(tmp_path) == [("dr-who", "therapist")]


@pytest.mark.parametrize(
    ("argv", "stdin", "message"),
    [
        (["--username", "dr-who", "--role", "therapist"], "short\n", "password"),
        (["--username", "x", "--role", "therapist"], "a-long-password\n", "username"),
        (["--username", "dr-who", "--role", "therapist"], "", "no password on standard input"),
    ],
)
def test_users_add_explains_bad_input_without_a_traceback(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    stdin: str,
    message: str,
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    assert main(["users", "add", *argv, "--password-stdin"]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_users_add_twice_says_the_name_is_taken(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for _ in range(2):
        monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
        code = main(["users", "add", "--username", "dr-who", "--role", "admin", "--password-stdin"])
    assert code == 2
    assert "is taken" in capsys.readouterr().err


def test_serve_refuses_demo_and_default_key_beyond_loopback(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert main(["serve", "--host", "0.0.0.0"]) == 2
    assert "TELEREHAB_SECRET_KEY" in capsys.readouterr().err
    monkeypatch.setenv("TELEREHAB_SECRET_KEY", "k3y-abcdefghijklmnopqrstuvwxyz0123456789")
    assert main(["serve", "--host", "0.0.0.0", "--demo"]) == 2
    assert "loopback" in capsys.readouterr().err


def test_demo_accounts_are_idempotent_and_keep_their_passwords(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'demo.db'}")
    upgrade_to_head(engine)
    factory = make_session_factory(engine, signer_for(tmp_path, None))
    passwords = PasswordService(1, 1024, 1)
    with factory() as db:
        first = ensure_demo_accounts(db, passwords, tmp_path)
    with factory() as db:
        second = ensure_demo_accounts(db, passwords, tmp_path)
        assert db.scalar(select(func.count()).select_from(Patient)) == 1
        therapist = db.scalar(select(User).where(User.username == first.therapist_username))
        assert therapist is not None
        assert passwords.verify(therapist.password_hash, first.therapist_password)
    assert first == second
    assert json.loads((tmp_path / LOGINS_FILE).read_text())["patient_code"] == "demo-0001"
    assert (tmp_path / LOGINS_FILE).stat().st_mode & 0o777 == 0o600
    engine.dispose()
