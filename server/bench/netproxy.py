"""A TCP proxy that makes a slow network on loopback (no netem needed): delay, jitter, drops.

Every chunk read from either side is delivered to the other ``delay`` plus an exponential
excess (mean = standard deviation = ``jitter``) later, never before the chunk read before it
(a TCP stream keeps its order: so over a real link a late segment holds up the later ones).
``freeze`` stops delivery in both directions while the connections stay open (a dead network
or a hung router: nothing arrives, nothing is refused); ``thaw`` delivers what was held at
once (what a recovered link flushes); ``drop`` aborts every connection (RST: the peers see a
connection lost without a close handshake); ``close`` stops it all.

It runs its own event loop in a daemon thread, so synchronous tests and benchmarks drive it
(``with DelayProxy(port, delay=0.2, jitter=0.05) as proxy: ... proxy.port``). Measurement
tooling, never used by the service: ``telerehab bench link`` and the delayed-link tests
(``tests/web/test_delayed_link.py``) share this one proxy.
"""

from __future__ import annotations

import asyncio
import random
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

CHUNK = 65536  # [bytes] one read


@dataclass
class _Pipe:
    """One direction of one connection: chunks waiting with their release times."""

    writer: asyncio.StreamWriter
    queue: deque[tuple[float, bytes]] = field(default_factory=deque)
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    last: float = 0.0  # release time of the newest chunk [s, loop clock]


class DelayProxy:
    """Forwards 127.0.0.1:``port`` (its own) to 127.0.0.1:``target`` over a slow link."""

    def __init__(self, target: int, delay: float = 0.0, jitter: float = 0.0, seed: int = 0) -> None:
        self.target, self.delay, self.jitter = target, delay, jitter
        self._random = random.Random(seed)
        self._frozen = False
        self._writers: list[asyncio.StreamWriter] = []
        self._pipes: list[_Pipe] = []
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="delay-proxy", daemon=True)
        self.port = 0

    # ------------------------------------------------------------ control (any thread)
    def __enter__(self) -> DelayProxy:
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError("the delay proxy did not start")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set(self, delay: float | None = None, jitter: float | None = None) -> None:
        """Change the one-way delay and jitter [s] for chunks read from now on."""
        self.delay = self.delay if delay is None else delay
        self.jitter = self.jitter if jitter is None else jitter

    def freeze(self) -> None:
        """Hold every chunk (the connections stay open: nothing arrives, nothing fails)."""
        self._frozen = True

    def thaw(self) -> None:
        """Deliver again, starting with everything held."""
        self._frozen = False
        self._loop.call_soon_threadsafe(self._wake_all)

    def drop(self) -> None:
        """Abort every open connection (no close handshake reaches either side)."""
        self._loop.call_soon_threadsafe(self._abort_all)

    def close(self) -> None:
        """Abort everything and stop the proxy's loop."""
        if self._thread.is_alive():
            self.drop()
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5.0)

    # ------------------------------------------------------------ the loop (its thread)
    def _serve(self) -> None:
        asyncio.set_event_loop(self._loop)
        server = self._loop.run_until_complete(asyncio.start_server(self._connect, "127.0.0.1", 0))
        self.port = int(server.sockets[0].getsockname()[1])
        self._ready.set()
        self._loop.run_forever()

    async def _connect(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target)
        except OSError:
            writer.transport.abort()
            return
        self._writers += [writer, up_writer]
        down, up = _Pipe(writer), _Pipe(up_writer)
        self._pipes += [down, up]
        tasks = [
            asyncio.ensure_future(self._read(reader, up)),
            asyncio.ensure_future(self._read(up_reader, down)),
            asyncio.ensure_future(self._deliver(up)),
            asyncio.ensure_future(self._deliver(down)),
        ]
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        await asyncio.sleep(self.delay + 4 * self.jitter)  # let the last chunks through
        for task in tasks:
            task.cancel()
        for w in (writer, up_writer):
            w.close()

    async def _read(self, reader: asyncio.StreamReader, pipe: _Pipe) -> None:
        while chunk := await reader.read(CHUNK):
            excess = self._random.expovariate(1.0 / self.jitter) if self.jitter > 0 else 0.0
            release = max(self._loop.time() + self.delay + excess, pipe.last)
            pipe.last = release
            pipe.queue.append((release, chunk))
            pipe.wake.set()

    async def _deliver(self, pipe: _Pipe) -> None:
        while True:
            while not pipe.queue or self._frozen:
                pipe.wake.clear()
                await pipe.wake.wait()
            release, chunk = pipe.queue[0]
            wait = release - self._loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
                continue  # frozen meanwhile? the loop's head holds it
            pipe.queue.popleft()
            pipe.writer.write(chunk)
            await pipe.writer.drain()

    def _wake_all(self) -> None:
        for pipe in self._pipes:
            pipe.wake.set()

    def _abort_all(self) -> None:
        for writer in self._writers:
            transport: Any = writer.transport
            transport.abort()
        self._writers = []
        self._pipes = []
