"""One log-in attempt, built so that a flood of them cannot stall the service.

1. Both throttles admit the attempt first, reserving a place (username, then client
   address; see :mod:`server.throttle`): a locked key, or attempts in flight that already
   fill its limit, answer 429 with ``Retry-After`` before any work is done.
2. The account is looked up in a short read; no transaction is open while argon2 runs.
3. The password is checked on the password service's bounded pool (``password_hash_*``
   settings), off the event loop and off the request thread pool; a full queue answers 503.
4. The outcome settles the reservations and is audited in one short transaction.

On SQLite every transaction holds the write lock (``BEGIN IMMEDIATE``, see
``server.db.engine``), so hashing inside one made 60 concurrent log-ins queue on the lock
for up to 31 s and fail with "database is locked".
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import Request
from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import run_in_threadpool

from server.api.errors import ApiError
from server.db.audit import append_audit
from server.db.crud.users import get_user_by_username
from server.db.models import User
from server.schemas.common import NAME_PATTERN
from server.security import PasswordBusy


class LoginFailed(ApiError):
    def __init__(self) -> None:
        super().__init__(
            401,
            "incorrect username or password, or the account is deactivated",
            headers={"WWW-Authenticate": "Bearer"},
        )


class LoginThrottled(ApiError):
    def __init__(self, retry_after: int, what: str) -> None:
        hint = "(or ask an admin to reset the password)" if what == "username" else ""
        super().__init__(
            429,
            f"too many failed log-ins for this {what}; try again in {retry_after} s {hint}".strip(),
            headers={"Retry-After": str(retry_after)},
        )


class LoginBusy(ApiError):
    def __init__(self) -> None:
        super().__init__(
            503,
            "too many log-ins are being checked right now; try again in a second",
            headers={"Retry-After": "1"},
        )


def client_address(request: Request) -> str:
    """The client's address as the server sees it (uvicorn applies trusted proxy headers)."""
    return request.client.host if request.client is not None else "unknown"


def _admit(state: Any, username: str, address: str) -> None:
    wait = state.login_throttle.begin(username)
    if wait:
        raise LoginThrottled(wait, "username")
    wait = state.address_throttle.begin(address)
    if wait:
        state.login_throttle.end(username, None)
        raise LoginThrottled(wait, "address")


def _settle(state: Any, username: str, address: str, ok: bool | None) -> list[dict[str, Any]]:
    """Settle both reservations; the lockouts they started, as audit details."""
    locks = []
    if state.login_throttle.end(username, ok):
        locks.append({"username": _shown(username), "seconds": state.login_throttle.lockout})
    if state.address_throttle.end(address, False if ok is False else None):
        locks.append({"address": address, "seconds": state.address_throttle.lockout})
    return locks


def _shown(username: str) -> str:
    plausible = re.fullmatch(NAME_PATTERN, username) is not None
    return username if plausible else "<not a valid username>"


def _lookup(session_factory: sessionmaker[Session], username: str) -> User | None:
    """The account by username, read in a short transaction (None for implausible names)."""
    if re.fullmatch(NAME_PATTERN, username) is None:
        return None
    with session_factory() as db:
        user = get_user_by_username(db, username)
        db.expunge_all()
        return user


def _audit(
    session_factory: sessionmaker[Session],
    username: str,
    address: str,
    user: User | None,
    locks: list[dict[str, Any]],
) -> None:
    with session_factory() as db:
        if user is not None:
            append_audit(db, "auth.login", actor=user, target=f"user:{user.id}")
        else:
            details = {"username": _shown(username), "address": address}
            append_audit(db, "auth.login_failed", details=details)
        for lock in locks:
            action = "auth.login_locked" if "username" in lock else "auth.address_locked"
            append_audit(db, action, details=lock)
        db.commit()


async def authenticate(request: Request, username: str, password: str) -> User:
    """The active account for these credentials (401/429/503 otherwise); audited."""
    state = request.app.state
    address = client_address(request)
    _admit(state, username, address)
    ok: bool | None = None
    user: User | None = None
    try:
        user = await run_in_threadpool(_lookup, state.session_factory, username)
        matches = await state.passwords.check(user.password_hash if user else None, password)
        ok = bool(matches and user is not None and user.active)
    except PasswordBusy:
        raise LoginBusy() from None
    finally:
        locks = _settle(state, username, address, ok)
    await run_in_threadpool(
        _audit, state.session_factory, username, address, user if ok else None, locks
    )
    if not ok or user is None:
        raise LoginFailed()
    return user
