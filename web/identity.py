"""Who is behind a viser client connection.

viser has no authentication and identifies browsers only by a per-connection client id. The
server's authenticated proxy is the only way in for browsers (viser binds 127.0.0.1), and it
vouches for each connection it opens: before bridging, it asks :meth:`Admissions.admit` for
a one-time ticket for the authenticated :class:`Viewer`, and sends the ticket upstream in the
``X-Telerehab-Viewer`` header of its WebSocket handshake to viser. When that client becomes
a viser client, :meth:`Admissions.bind_client` looks the header up and binds the client id to
the viewer. A client without a valid ticket (a local process talking to the loopback port
directly, a replayed or expired ticket), or one whose handshake carries an ``Origin`` (only
browsers send one; the proxy never does), is closed by the view before viser sends it
anything: the loopback ports serve the proxy only.
"""

from __future__ import annotations

import secrets
import threading
import time
from dataclasses import dataclass
from typing import Any

TICKET_HEADER = "X-Telerehab-Viewer"
TICKET_TTL = 30.0  # [s] a ticket must be used this soon after the proxy asked for it


@dataclass(frozen=True)
class Viewer:
    """An authenticated person watching one view: account id, name and role."""

    user_id: int
    username: str
    role: str  # therapist | patient


class Admissions:
    """One-time tickets from the proxy and the client-id -> viewer bindings of one view."""

    def __init__(self, ttl: float = TICKET_TTL) -> None:
        self.ttl = ttl
        self._pending: dict[str, tuple[Viewer, float]] = {}
        self._clients: dict[int, Viewer] = {}
        self._lock = threading.Lock()

    def admit(self, viewer: Viewer) -> str:
        """A fresh ticket for ``viewer``; valid once, for ``ttl`` seconds."""
        ticket = secrets.token_urlsafe(24)
        now = time.monotonic()
        with self._lock:
            self._pending = {t: v for t, v in self._pending.items() if v[1] > now}
            self._pending[ticket] = (viewer, now + self.ttl)
        return ticket

    def redeem(self, ticket: str | None) -> Viewer | None:
        """The viewer of a pending, unexpired ticket (consumed), else None."""
        if not ticket:
            return None
        with self._lock:
            entry = self._pending.pop(ticket, None)
        if entry is None or entry[1] < time.monotonic():
            return None
        return entry[0]

    def bind_client(self, client_id: int, ticket: str | None) -> Viewer | None:
        """Bind a viser client to the viewer its ticket names (None: anonymous)."""
        viewer = self.redeem(ticket)
        if viewer is not None:
            with self._lock:
                self._clients[client_id] = viewer
        return viewer

    def viewer_of(self, client_id: int | None) -> Viewer | None:
        """The viewer bound to ``client_id``, or None for anonymous clients."""
        if client_id is None:
            return None
        with self._lock:
            return self._clients.get(client_id)

    def forget(self, client_id: int) -> Viewer | None:
        """Drop a disconnected client's binding."""
        with self._lock:
            return self._clients.pop(client_id, None)

    def viewers(self) -> list[Viewer]:
        """Everyone connected right now (one entry per connection)."""
        with self._lock:
            return list(self._clients.values())


def live_connection(server: Any, client_id: int) -> Any | None:
    """The raw ``websockets`` connection of viser client ``client_id`` (None if gone).

    viser 1.1.1 keeps it in ``ViserServer._websock_server._live_connections`` (private; the
    version is pinned in pyproject.toml and ``tests/web`` checks this lookup).
    """
    try:
        return server._websock_server._live_connections[client_id]
    except (AttributeError, KeyError, TypeError):
        return None


def handshake_ticket(server: Any, client_id: int) -> str | None:
    """The ticket header of the WebSocket handshake that opened viser client ``client_id``.

    viser 1.1.1 keeps the raw connection of each live client in
    ``ViserServer._websock_server._live_connections`` (private; the version is pinned in
    pyproject.toml and ``tests/web`` checks this lookup). Any failure means anonymous.
    """
    try:
        connection = server._websock_server._live_connections[client_id]
        value = connection.request.headers.get(TICKET_HEADER)
    except (AttributeError, KeyError, TypeError):
        return None
    return str(value) if value else None
