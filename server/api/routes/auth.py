"""Log-in (bearer token or httpOnly cookie), log-out, your password, and the current account.

Log-out and a password change revoke every token of the account (its token version is
bumped) and close its open live and view sockets (``server.api.sockets``).
"""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Depends, Form, Request, Response
from sqlalchemy.orm import Session

from server.api.deps import (
    SESSION_COOKIE,
    CurrentUser,
    DbDep,
    PasswordsDep,
    SettingsDep,
    SocketsDep,
    ThrottleDep,
    TokensDep,
    bearer_scheme,
    check_origin,
)
from server.api.errors import ApiError
from server.api.sockets import OpenSockets
from server.db.audit import append_audit
from server.db.crud.patients import patient_ids_of_user
from server.db.crud.users import get_user_by_username, revoke_tokens
from server.db.models import User
from server.schemas.common import ERROR_RESPONSES, NAME_PATTERN, ErrorPublic
from server.schemas.users import MePublic, PasswordChange, TokenPublic, UserPublic
from server.security import PasswordService, token_account
from server.throttle import LoginThrottle

router = APIRouter(
    tags=["auth"],
    responses={
        **ERROR_RESPONSES,
        429: {
            "model": ErrorPublic,
            "description": "too many failed log-ins for this username; see Retry-After [s]",
        },
    },
)

FormUsername = Annotated[str, Form(min_length=1, max_length=256)]
FormPassword = Annotated[str, Form(min_length=1, max_length=1024)]
FormGrantType = Annotated[str | None, Form(pattern="^password$")]


class _Failed(ApiError):
    def __init__(self) -> None:
        super().__init__(
            401,
            "incorrect username or password, or the account is deactivated",
            headers={"WWW-Authenticate": "Bearer"},
        )


class _Throttled(ApiError):
    def __init__(self, retry_after: int) -> None:
        super().__init__(
            429,
            f"too many failed log-ins for this username; try again in {retry_after} s "
            "(or ask an admin to reset the password)",
            headers={"Retry-After": str(retry_after)},
        )


def _authenticate(
    db: Session,
    passwords: PasswordService,
    throttle: LoginThrottle,
    username: str,
    password: str,
) -> User:
    """The account for these credentials; audits the attempt either way.

    A username locked by :class:`LoginThrottle` is refused (429) before any password check.
    """
    wait = throttle.retry_after(username)
    if wait:
        raise _Throttled(wait)
    plausible = re.fullmatch(NAME_PATTERN, username) is not None
    user = get_user_by_username(db, username) if plausible else None
    if user is None:
        passwords.burn(password)
    ok = user is not None and passwords.verify(user.password_hash, password) and user.active
    if user is None or not ok:
        shown = username if plausible else "<not a valid username>"
        append_audit(db, "auth.login_failed", details={"username": shown})
        if throttle.failed(username):
            append_audit(
                db, "auth.login_locked", details={"username": shown, "seconds": throttle.lockout}
            )
        db.commit()
        raise _Failed()
    throttle.succeeded(username)
    append_audit(db, "auth.login", actor=user, target=f"user:{user.id}")
    db.commit()
    return user


@router.post("/api/auth/token")
def issue_token(
    username: FormUsername,
    password: FormPassword,
    db: DbDep,
    passwords: PasswordsDep,
    tokens: TokensDep,
    throttle: ThrottleDep,
    grant_type: FormGrantType = None,
) -> TokenPublic:
    """OAuth2 password flow: form fields ``username`` and ``password`` -> bearer token."""
    user = _authenticate(db, passwords, throttle, username, password)
    return TokenPublic(access_token=tokens.issue(user), expires_in=tokens.lifetime)


@router.post("/api/auth/login")
def login(
    username: FormUsername,
    password: FormPassword,
    response: Response,
    db: DbDep,
    passwords: PasswordsDep,
    tokens: TokensDep,
    settings: SettingsDep,
    throttle: ThrottleDep,
) -> TokenPublic:
    """Like ``/api/auth/token``, and also sets the httpOnly session cookie (browser views)."""
    user = _authenticate(db, passwords, throttle, username, password)
    token = tokens.issue(user)
    response.set_cookie(
        SESSION_COOKIE,
        token,
        max_age=tokens.lifetime,
        httponly=True,
        samesite="strict",
        secure=settings.effective_cookie_secure,
        path="/",
    )
    return TokenPublic(access_token=token, expires_in=tokens.lifetime)


@router.post("/api/auth/logout", status_code=204)
def logout(
    request: Request,
    response: Response,
    db: DbDep,
    tokens: TokensDep,
    settings: SettingsDep,
    sockets: SocketsDep,
    bearer: Annotated[str | None, Depends(bearer_scheme)],
) -> None:
    """Clear the session cookie and revoke the account's tokens: every log-in of the account
    ends, its open live and view sockets close at once (answers 204 without a log-in too)."""
    token = bearer or request.cookies.get(SESSION_COOKIE)
    user = token_account(db, tokens.decode(token)) if token else None
    if user is not None:
        if not bearer:  # cookie log-out: the same CSRF guard as any unsafe cookie request
            check_origin(request, settings)
        _revoke(db, sockets, user, "auth.logout", actor=user)
    response.delete_cookie(
        SESSION_COOKIE,
        path="/",
        httponly=True,
        samesite="strict",
        secure=settings.effective_cookie_secure,
    )


def _revoke(db: Session, sockets: OpenSockets, user: User, action: str, actor: User) -> None:
    """Bump the token version (already-hashed password changes flush with it), audit, commit,
    then close the account's open sockets."""
    revoke_tokens(db, user)
    append_audit(db, action, actor=actor, target=f"user:{user.id}")
    db.commit()
    sockets.revoke(user.id)


@router.post("/api/me/password", status_code=204)
def change_password(
    body: PasswordChange,
    user: CurrentUser,
    db: DbDep,
    passwords: PasswordsDep,
    sockets: SocketsDep,
) -> None:
    """Change your password; every token of your account (this one too) is refused afterwards
    and your open sockets close: log in again with the new password."""
    if not passwords.verify(user.password_hash, body.current_password):
        raise ApiError(403, "the current password is not correct; nothing was changed")
    user.password_hash = passwords.hash(body.new_password)
    _revoke(db, sockets, user, "user.password_change", actor=user)


@router.get("/api/me")
def me(user: CurrentUser, db: DbDep) -> MePublic:
    """The logged-in account; for a patient, the ids of their linked patient records."""
    public = UserPublic.model_validate(user).model_dump()
    return MePublic(**public, patient_ids=patient_ids_of_user(db, user))
