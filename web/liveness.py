"""Is a client still there, how far away is it, and what did it see? Heartbeats and frames.

* :class:`Heartbeat`: round trips and unanswered heartbeats of one connection, measured on
  the server's own clock only (send time to answer time), for the live WebSocket and the
  3D views alike;
* :class:`FrameLog`: which frame (iteration, episode, worker sample time) a connection was
  sent when, so the frame a client saw when it acted can be estimated as the one sent one
  round trip before its message arrived (down + up = the round trip, whatever the split);
* :class:`Liveness`: the heartbeat a viser client must answer (below).

Is a viser client still there? A heartbeat its page must answer.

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
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from viser import _messages

HEARTBEAT_KEY = "telerehab-heartbeat"  # never written: the answer is always "no value"
PREFIX = "telerehab-hb-"
WINDOW = 20  # heartbeats the round-trip median and the loss share are taken over
FRAMES = 256  # frames a FrameLog remembers (8.5 s at 30 Hz)


@dataclass(frozen=True)
class HeartbeatStats:
    """What a connection's recent heartbeats say."""

    rtt: float  # median round trip of the answered ones [s]; NaN: none answered
    loss: float  # share of the recent ones, due by now, never answered in time [-]
    silent_for: float  # since the newest answer (or the first heartbeat) [s]
    answered: bool  # any heartbeat answered at all


class Heartbeat:
    """Heartbeats of one connection: :meth:`sent` an id, :meth:`answered` it; thread-safe."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._pending: dict[str, float] = {}
        self._recent: deque[tuple[float, float]] = deque(maxlen=WINDOW)  # (sent, rtt or inf)
        self._last: float | None = None  # newest answer [s]
        self._first: float | None = None  # first heartbeat [s]
        self._lock = threading.Lock()

    def sent(self, ident: str) -> None:
        """A heartbeat ``ident`` left now."""
        with self._lock:
            now = self.clock()
            self._first = now if self._first is None else self._first
            self._pending[ident] = now
            while len(self._pending) > WINDOW:  # the oldest unanswered: lost
                old = next(iter(self._pending))
                self._recent.append((self._pending.pop(old), math.inf))

    def answered(self, ident: str) -> float | None:
        """Heartbeat ``ident`` came back now; returns its round trip [s] (None: unknown)."""
        with self._lock:
            sent = self._pending.pop(ident, None)
            if sent is None:
                return None
            now = self.clock()
            self._last = now
            self._recent.append((sent, now - sent))
            return now - sent

    def stats(self, timeout: float) -> HeartbeatStats:
        """The recent heartbeats' round trip and loss; ``timeout`` [s]: an answer later than
        this (or none by now) counts as lost."""
        with self._lock:
            now = self.clock()
            done = list(self._recent) + [(t, math.inf) for t in self._pending.values()]
        due = [rtt for sent, rtt in done if rtt < math.inf or now - sent > timeout]
        rtts = sorted(rtt for rtt in due if rtt < math.inf)
        rtt = rtts[len(rtts) // 2] if rtts else math.nan
        loss = sum(1 for r in due if r > timeout) / len(due) if due else 0.0
        since = self._last if self._last is not None else self._first
        silent = now - since if since is not None else 0.0
        return HeartbeatStats(rtt, loss, silent, self._last is not None)


@dataclass(frozen=True)
class SentFrame:
    """A frame as a connection was sent it."""

    sent: float  # the server's clock when it left [s]
    iteration: int
    episode: int
    time: float  # the worker's sample time in the episode [s]


class FrameLog:
    """The frames one connection (or one view's clients) was sent, newest last."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._frames: deque[SentFrame] = deque(maxlen=FRAMES)
        self._lock = threading.Lock()

    def add(self, iteration: int, episode: int, sample_time: float) -> None:
        """A frame of (iteration, episode) at the worker's ``sample_time`` [s] left now."""
        with self._lock:
            self._frames.append(SentFrame(self.clock(), iteration, episode, sample_time))

    def seen(self, rtt: float) -> SentFrame | None:
        """The frame on the client's screen when its message now arriving was sent: the
        newest one sent at least ``rtt`` [s] ago (None: none that old, or rtt unknown)."""
        if not math.isfinite(rtt):
            return None
        cutoff = self.clock() - rtt
        with self._lock:
            older = [f for f in self._frames if f.sent <= cutoff]
        return older[-1] if older else None


class Liveness:
    """Sends heartbeats to one viser server's clients and reports who answered.

    :meth:`ping` asks one client at once (the dragging client, every publish tick);
    :meth:`ping_all` every connected client (each heartbeat period), so every viewer has a
    measured round trip and loss (:meth:`stats`).
    """

    def __init__(self, server: Any, answered: Callable[[int], None]) -> None:
        self.server = server
        self._answered = answered
        self._count = itertools.count()
        self.beats: dict[int, Heartbeat] = {}
        server._websock_server.register_handler(
            _messages.LocalStorageGetItemResponseMessage, self._on_answer
        )

    def ping(self, client_id: int) -> bool:
        """Ask ``client_id`` to answer now; False when it is not connected."""
        client = self.server.get_clients().get(client_id)
        if client is None:
            return False
        ident = f"{PREFIX}{next(self._count)}"
        request = _messages.LocalStorageGetItemRequestMessage(key=HEARTBEAT_KEY, request_uuid=ident)
        self.beats.setdefault(client_id, Heartbeat()).sent(ident)
        client._websock_connection.queue_message(request)
        client.flush()
        return True

    def ping_all(self) -> None:
        """Ask every connected client to answer now."""
        for client_id in list(self.server.get_clients()):
            self.ping(int(client_id))

    def forget(self, client_id: int) -> None:
        """``client_id`` left: drop its heartbeats."""
        self.beats.pop(client_id, None)

    def stats(self, timeout: float) -> dict[int, HeartbeatStats]:
        """Round trip and loss of every client that was sent a heartbeat."""
        return {cid: beat.stats(timeout) for cid, beat in list(self.beats.items())}

    def _on_answer(self, client_id: int, message: Any) -> None:
        ident = str(getattr(message, "request_uuid", ""))
        if ident.startswith(PREFIX):
            beat = self.beats.get(int(client_id))
            if beat is not None:
                beat.answered(ident)
            self._answered(int(client_id))
