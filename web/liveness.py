"""Is a viser client still there? A heartbeat its page must answer.

viser's own keep-alive is the WebSocket ping of the ``websockets`` library (every 20 s, not
configurable through ``ViserServer``), and a browser answers pings in its network stack even
when the page's script is frozen. So a view proves a dragging client alive itself: while a
drag lasts it asks that client for a (non-existent) ``localStorage`` key at every publish
tick, a request viser 1.1.1's browser client answers from its script. Each answer, like each
of the client's own drag events, marks the client alive (:meth:`web.forces.DragSpring.alive`);
a client that answers nothing loses its drag force within the session's input TTL.

viser exposes the request only through a blocking call (``ClientHandle.local_storage
.get_item``), so this module queues the request and listens for the answer on viser's
private per-client connection and message-handler registry (viser 1.1.1 is pinned in
``pyproject.toml``; ``tests/web/test_frozen_viewer.py`` checks the lookup).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

from viser import _messages

HEARTBEAT_KEY = "telerehab-heartbeat"  # never written: the answer is always "no value"
PREFIX = "telerehab-hb-"


class Liveness:
    """Sends heartbeats to one viser server's clients and reports who answered."""

    def __init__(self, server: Any, answered: Callable[[int], None]) -> None:
        self.server = server
        self._answered = answered
        self._count = itertools.count()
        server._websock_server.register_handler(
            _messages.LocalStorageGetItemResponseMessage, self._on_answer
        )

    def ping(self, client_id: int) -> bool:
        """Ask ``client_id`` to answer now; False when it is not connected."""
        client = self.server.get_clients().get(client_id)
        if client is None:
            return False
        request = _messages.LocalStorageGetItemRequestMessage(
            key=HEARTBEAT_KEY, request_uuid=f"{PREFIX}{next(self._count)}"
        )
        client._websock_connection.queue_message(request)
        client.flush()
        return True

    def _on_answer(self, client_id: int, message: Any) -> None:
        if str(getattr(message, "request_uuid", "")).startswith(PREFIX):
            self._answered(int(client_id))
