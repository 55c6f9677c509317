"""Accounts."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.crud.pagination import page
from server.db.models import User
from server.vocabulary import Role


class UsernameTakenError(Exception):
    """Another account already has this username."""


def create_user(db: Session, username: str, role: Role, password_hash: str) -> User:
    """Add an account (flushes; the caller commits). Raises ``UsernameTakenError``."""
    user = User(username=username, role=role, password_hash=password_hash, active=True)
    try:
        with db.begin_nested():
            db.add(user)
    except IntegrityError:
        raise UsernameTakenError(f"username {username!r} is taken") from None
    return user


def get_user(db: Session, user_id: int) -> User | None:
    return db.get(User, user_id)


def usernames(db: Session, user_ids: Iterable[int | None]) -> dict[int, str]:
    """The username of each account id (``None`` and unknown ids are left out)."""
    ids = sorted({i for i in user_ids if i is not None})
    if not ids:
        return {}
    rows = db.execute(select(User.id, User.username).where(User.id.in_(ids)))
    return {row.id: row.username for row in rows}


def get_user_by_username(db: Session, username: str) -> User | None:
    return db.scalar(select(User).where(User.username == username))


def list_users(db: Session, *, limit: int, offset: int) -> tuple[Sequence[User], int]:
    return page(db, select(User), limit=limit, offset=offset, order_by=User.id)


def set_user_active(db: Session, user: User, active: bool) -> User:
    """Activate or deactivate; deactivation also revokes every token (no commit)."""
    user.active = active
    if not active:
        user.token_version += 1
    db.flush()
    return user


def revoke_tokens(db: Session, user: User) -> User:
    """Bump the token version: every token issued so far is refused from now on (no commit)."""
    user.token_version += 1
    db.flush()
    return user


def set_password(db: Session, user: User, password_hash: str) -> User:
    """Store a new password hash and revoke the account's tokens (no commit)."""
    user.password_hash = password_hash
    return revoke_tokens(db, user)
