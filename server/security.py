"""Passwords (argon2id via argon2-cffi), access tokens (JWT HS256 via pyjwt), the secret key.

A token names its account (``sub``), role and the account's token version (``ver``) at the
time it was issued. :func:`token_account` accepts it only while the account is active and
still at that version: deactivation, a password change and log-out bump the version
(``server.db.crud.users.revoke_tokens``), which refuses every older token at once.
"""

from __future__ import annotations

import asyncio
import os
import secrets
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any, TypeVar

import jwt
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from sqlalchemy.orm import Session

from server.db.models import User
from server.db.types import utcnow
from server.files import private_directory
from server.settings import MIN_SECRET_KEY_LENGTH, Settings

T = TypeVar("T")
SECRET_KEY_FILE = "secret_key"
TOKEN_ISSUER = "telerehab"
JWT_ALGORITHM = "HS256"


class PasswordBusy(Exception):
    """Too many password computations are already waiting; try again shortly."""


class PasswordService:
    """Hash and verify passwords; the cost parameters come from the settings.

    Every computation runs on a pool of ``concurrency`` threads (argon2 releases the GIL), so
    a flood of log-ins costs at most ``concurrency`` x ``memory_cost`` and never more CPU
    than that; at most ``queue`` computations wait, further ones raise :class:`PasswordBusy`
    at once. Callers must not hold a database transaction while they wait.
    """

    def __init__(
        self,
        time_cost: int,
        memory_cost: int,
        parallelism: int,
        concurrency: int = 2,
        queue: int = 64,
    ) -> None:
        self._hasher = PasswordHasher(
            time_cost=time_cost,
            memory_cost=max(memory_cost, 8 * parallelism),
            parallelism=parallelism,
        )
        self._dummy_hash = self._hasher.hash(secrets.token_urlsafe(16))
        self._pool = ThreadPoolExecutor(concurrency, thread_name_prefix="argon2")
        self._queue = queue
        self._waiting = 0
        self._lock = threading.Lock()

    @classmethod
    def from_settings(cls, settings: Settings) -> PasswordService:
        return cls(
            settings.argon2_time_cost,
            settings.argon2_memory_cost,
            settings.argon2_parallelism,
            settings.password_hash_concurrency,
            settings.password_hash_queue,
        )

    def _submit(self, fn: Callable[..., T], *args: Any) -> Future[T]:
        with self._lock:
            if self._waiting >= self._queue:
                raise PasswordBusy(f"{self._waiting} password checks are already waiting")
            self._waiting += 1
        future = self._pool.submit(fn, *args)
        future.add_done_callback(self._done)
        return future

    def _done(self, _future: Future[Any]) -> None:
        with self._lock:
            self._waiting -= 1

    def hash(self, password: str) -> str:
        return self._submit(self._hasher.hash, _utf8(password)).result()

    def verify(self, password_hash: str, password: str) -> bool:
        return self._submit(self._verify_now, password_hash, password).result()

    async def check(self, password_hash: str | None, password: str) -> bool:
        """Verify without blocking the event loop; ``None`` (unknown account) spends the time
        of one verification and answers False (unknown users answer as slowly as known)."""
        target = self._dummy_hash if password_hash is None else password_hash
        ok = await asyncio.wrap_future(self._submit(self._verify_now, target, password))
        return ok and password_hash is not None

    def _verify_now(self, password_hash: str, password: str) -> bool:
        try:
            return self._hasher.verify(password_hash, _utf8(password))
        except (VerifyMismatchError, VerificationError, InvalidHashError):
            return False


def _utf8(password: str) -> bytes:
    """UTF-8 bytes of any str, lone surrogates included (they must not crash a log-in)."""
    return password.encode("utf-8", "surrogatepass")


@dataclass(frozen=True)
class TokenClaims:
    """What a valid access token says."""

    user_id: int
    role: str
    expires_at: float  # POSIX time [s]; long-lived sockets close when it passes
    version: int = 0  # the account's token version when the token was issued


class TokenService:
    """Issue and check signed access tokens."""

    def __init__(self, secret_key: str, lifetime: int) -> None:
        self._key = secret_key
        self.lifetime = lifetime  # [s]

    def issue(self, user: User) -> str:
        now = utcnow()
        claims = {
            "sub": str(user.id),
            "role": user.role,
            "ver": user.token_version,
            "iss": TOKEN_ISSUER,
            "iat": now,
            "exp": now + timedelta(seconds=self.lifetime),
        }
        return jwt.encode(claims, self._key, algorithm=JWT_ALGORITHM)

    def decode(self, token: str) -> TokenClaims | None:
        """The claims of a valid, unexpired token; ``None`` for anything else."""
        try:
            claims = jwt.decode(
                token,
                self._key,
                algorithms=[JWT_ALGORITHM],
                issuer=TOKEN_ISSUER,
                options={"require": ["exp", "iat", "sub", "iss", "ver"]},
            )
            version = claims["ver"]
            if not isinstance(version, int) or isinstance(version, bool):
                return None
            return TokenClaims(
                user_id=int(claims["sub"]),
                role=str(claims["role"]),
                expires_at=float(claims["exp"]),
                version=version,
            )
        except (jwt.PyJWTError, KeyError, ValueError, TypeError):
            return None


def token_account(db: Session, claims: TokenClaims | None) -> User | None:
    """The account a decoded token stands for, if it is active and the token not revoked."""
    user = db.get(User, claims.user_id) if claims is not None else None
    if claims is None or user is None or not user.active:
        return None
    return user if user.token_version == claims.version else None


def load_or_create_secret_key(settings: Settings) -> str:
    """The configured key, or (loopback only) a random key kept in ``data_dir/secret_key``."""
    if settings.secret_key is not None:
        return settings.secret_key.get_secret_value()
    if not settings.loopback:  # Settings already refuse this; keep the guard local too
        raise ValueError("secret_key is required when the host is not loopback")
    return read_or_create_key_file(settings.data_dir / SECRET_KEY_FILE)


def read_or_create_key_file(path: Path) -> str:
    """Create the key file atomically (write a temporary file, then hard-link it)."""
    private_directory(path.parent)
    if not path.exists():
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as handle:
            handle.write(secrets.token_urlsafe(48) + "\n")
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass  # another process won the race; use its key
        finally:
            tmp.unlink()
    os.chmod(path, 0o600)  # a key file copied in with a looser mode is tightened
    key = path.read_text().strip()
    if len(key) < MIN_SECRET_KEY_LENGTH:
        raise ValueError(
            f"{path} holds a key shorter than {MIN_SECRET_KEY_LENGTH} characters; "
            "delete it to generate a new one"
        )
    return key
