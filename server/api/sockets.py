"""The open live and /viz sockets of each account, so that revoking a log-in closes them.

Deactivation, a password change and log-out bump the account's token version (so no old
token opens anything new) and call :meth:`OpenSockets.revoke`, which wakes every open socket
of that account at once, from any thread; each socket then closes with 4401. As a backstop
every socket also re-checks its credential against the database every :data:`RECHECK`
seconds, so a revocation made by another process (``telerehab users deactivate``) closes it
too, a little later.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import run_in_threadpool

from server.db.models import User

CLOSE_CODE = 4401  # the socket's credential expired or was revoked: log in again
RECHECK = 5.0  # [s] how often an open socket re-checks its credential in the database
EXPIRED = "token expired; log in again"
REVOKED = "your log-in was revoked (log-out, password change or deactivation); log in again"


@dataclass
class SocketCredential:
    """Whose token keeps a socket open, at which token version, and until when."""

    user_id: int
    version: int
    expires_at: float  # POSIX time [s]; a renewal may push it back


@dataclass(eq=False)
class SocketWatch:
    """One open socket's revocation flag; set from any thread."""

    loop: asyncio.AbstractEventLoop
    event: asyncio.Event = field(default_factory=asyncio.Event)

    def revoke(self) -> None:
        with contextlib.suppress(RuntimeError):  # the socket's loop is gone: nothing is open
            self.loop.call_soon_threadsafe(self.event.set)


class OpenSockets:
    """Open sockets per account (one instance per web process, on ``app.state.sockets``)."""

    def __init__(self) -> None:
        self._by_user: dict[int, set[SocketWatch]] = {}
        self._lock = threading.Lock()

    @contextlib.contextmanager
    def watch(self, user_id: int) -> Iterator[SocketWatch]:
        """Register the calling socket (inside its event loop) while the block runs."""
        entry = SocketWatch(asyncio.get_running_loop())
        with self._lock:
            self._by_user.setdefault(user_id, set()).add(entry)
        try:
            yield entry
        finally:
            with self._lock:
                entries = self._by_user.get(user_id, set())
                entries.discard(entry)
                if not entries:
                    self._by_user.pop(user_id, None)

    def revoke(self, user_id: int) -> int:
        """Wake every open socket of ``user_id`` so it closes; returns how many."""
        with self._lock:
            entries = list(self._by_user.get(user_id, ()))
        for entry in entries:
            entry.revoke()
        return len(entries)

    def count(self, user_id: int) -> int:
        with self._lock:
            return len(self._by_user.get(user_id, ()))


def credential_valid(session_factory: sessionmaker[Session], credential: SocketCredential) -> bool:
    """Whether the account is still active and at the credential's token version."""
    with session_factory() as db:
        user = db.get(User, credential.user_id)
        return user is not None and user.active and user.token_version == credential.version


async def until_closed(
    credential: SocketCredential, watch: SocketWatch, still_valid: Callable[[], bool]
) -> str:
    """Wait until the socket must close; returns why (a close reason for the client).

    ``still_valid()`` (blocking, run in the thread pool) re-checks the credential in the
    database every :data:`RECHECK` seconds.
    """
    while (remaining := credential.expires_at - time.time()) > 0:
        try:
            await asyncio.wait_for(watch.event.wait(), min(remaining, RECHECK))
            return REVOKED
        except TimeoutError:
            if not await run_in_threadpool(still_valid):
                return REVOKED
    return EXPIRED
