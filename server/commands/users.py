"""``telerehab users``: manage accounts from the command line (add, list, deactivate, and
link a patient account to a patient record, as an admin would)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from server.commands._common import (
    CommandError,
    describe_validation_error,
    fail,
    open_database,
    settings_from,
)
from server.vocabulary import ROLES


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("users", help="manage accounts (add, list, deactivate)")
    parser.add_argument("--data-dir", type=Path, help="directory of the default SQLite database")
    parser.add_argument("--database-url", help="override TELEREHAB_DATABASE_URL")
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    add = actions.add_parser("add", help="create an account; the password is read from stdin")
    add.add_argument("--username", required=True)
    add.add_argument("--role", required=True, choices=ROLES)
    add.add_argument(
        "--password-stdin",
        action="store_true",
        required=True,
        help="read the password from the first line of standard input",
    )
    actions.add_parser("list", help="print every account")
    off = actions.add_parser("deactivate", help="block an account's log-in")
    off.add_argument("--username", required=True)
    link = actions.add_parser("link", help="link a patient account to a patient record")
    link.add_argument("--username", required=True, help="the patient account")
    link.add_argument("--patient-id", type=int, required=True, help="the record's id")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except CommandError as exc:
        return fail(str(exc))


def _open(args: argparse.Namespace) -> Any:
    from server.security import PasswordService

    settings = settings_from(data_dir=args.data_dir, database_url=args.database_url)
    factory, engine = open_database(settings)
    return factory, PasswordService.from_settings(settings), engine


def _run(args: argparse.Namespace) -> int:
    factory, passwords, engine = _open(args)
    try:
        with factory() as db:
            handlers = {"add": _add, "list": _list, "deactivate": _deactivate, "link": _link}
            handler = handlers[args.action]
            return handler(args, db, passwords)
    finally:
        engine.dispose()


def _read_password() -> str:
    line = sys.stdin.readline()
    if not line:
        raise CommandError("no password on standard input (pipe it in: echo ... | telerehab ...)")
    return line.rstrip("\r\n")


def _add(args: argparse.Namespace, db: Any, passwords: Any) -> int:
    from pydantic import ValidationError

    from server.db.audit import append_audit
    from server.db.crud.users import UsernameTakenError, create_user
    from server.schemas.users import UserCreate

    try:
        body = UserCreate(username=args.username, role=args.role, password=_read_password())
    except ValidationError as exc:
        raise CommandError(describe_validation_error(exc, "field")) from None
    try:
        user = create_user(db, body.username, body.role, passwords.hash(body.password))
    except UsernameTakenError as exc:
        raise CommandError(f"{exc}; choose another username") from None
    append_audit(
        db,
        "user.create",
        target=f"user:{user.id}",
        details={"username": user.username, "role": user.role, "via": "cli"},
    )
    db.commit()
    print(f"created {user.role} {user.username!r} (id {user.id})")
    return 0


def _list(args: argparse.Namespace, db: Any, passwords: Any) -> int:
    from sqlalchemy import select

    from server.db.models import User

    for user in db.scalars(select(User).order_by(User.id)):
        state = "active" if user.active else "inactive"
        print(f"{user.id}\t{user.username}\t{user.role}\t{state}")
    return 0


def _deactivate(args: argparse.Namespace, db: Any, passwords: Any) -> int:
    from server.db.audit import append_audit
    from server.db.crud.users import get_user_by_username, set_user_active

    user = get_user_by_username(db, args.username)
    if user is None:
        raise CommandError(f"no account {args.username!r}; see `telerehab users list`")
    set_user_active(db, user, False)  # also revokes the account's tokens
    append_audit(db, "user.deactivate", target=f"user:{user.id}", details={"via": "cli"})
    db.commit()
    print(f"deactivated {user.username!r}")
    return 0


def _link(args: argparse.Namespace, db: Any, passwords: Any) -> int:
    from server.db.crud.patients import PatientConflictError, get_patient, link_account
    from server.db.crud.users import get_user_by_username

    user = get_user_by_username(db, args.username)
    if user is None or user.role != "patient":
        raise CommandError(f"no patient account {args.username!r}; see `telerehab users list`")
    patient = get_patient(db, args.patient_id, for_update=True)
    if patient is None:
        raise CommandError(f"no patient record {args.patient_id}; its therapist sees the id")
    try:
        link_account(db, patient, user, None, how="cli")
    except PatientConflictError:
        raise CommandError(
            "the record already has a log-in, or this account is linked to another record"
        ) from None
    db.commit()
    print(f"linked {user.username!r} to patient record {patient.id}")
    return 0
