"""A raw client of the live socket (``/api/sessions/{id}/live``) for benchmarks and tests.

It answers the server's heartbeats (``ping`` -> ``pong``) as the dashboard does, keeps every
frame with its arrival time (``time.monotonic()``), and sends a browser human's force with
the echo of the newest frame it has (``seen``), as the therapist's page does.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator
from typing import Any

import websockets


class LiveClient:
    """One live-socket connection; :meth:`run` reads until the socket ends."""

    def __init__(self, ws: Any, answer: bool = True) -> None:
        self.ws = ws
        self.answer = answer  # answer heartbeats (False: a client that never does)
        self.frames: list[tuple[float, dict[str, Any]]] = []  # (arrival [s], frame)
        self.errors: list[str] = []
        self.closed = asyncio.Event()

    @property
    def latest(self) -> dict[str, Any] | None:
        """The newest frame received (None: none yet)."""
        return self.frames[-1][1] if self.frames else None

    async def run(self) -> None:
        """Read frames, answer heartbeats, note errors; returns when the socket ends."""
        try:
            async for raw in self.ws:
                ping = self._take(json.loads(raw))
                if self.answer and ping is not None:
                    await self.ws.send(json.dumps({"type": "pong", "id": ping}))
        except websockets.ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def _take(self, message: dict[str, Any]) -> str | None:
        """Keep one message; a heartbeat's id to answer, else None."""
        if message.get("type") == "ping":
            return str(message.get("id"))
        if message.get("type") == "error":
            self.errors.append(str(message.get("detail")))
        else:
            self.frames.append((time.monotonic(), message))
        return None

    def seen(self) -> dict[str, Any] | None:
        """The echo of the newest episode frame (None outside an episode)."""
        frame = self.latest
        if frame is None or frame.get("phase") != "episode":
            return None
        return {k: frame[k] for k in ("iteration", "episode", "time")}

    async def push(self, fx: float, fy: float, echo: bool = True) -> None:
        """Send a force [N] (with the echo of the newest frame when ``echo``)."""
        message: dict[str, Any] = {"type": "force", "fx": fx, "fy": fy, "t": time.time()}
        seen = self.seen() if echo else None
        if seen is not None:
            message["seen"] = seen
        await self.ws.send(json.dumps(message))

    async def release(self) -> None:
        """Let go of the handle."""
        await self.ws.send(json.dumps({"type": "release"}))


@contextlib.asynccontextmanager
async def live_client(url: str, origin: str, answer: bool = True) -> AsyncIterator[LiveClient]:
    """A connected :class:`LiveClient` reading in a task until the block ends."""
    async with websockets.connect(
        url, additional_headers={"Origin": origin}, open_timeout=15, max_size=None
    ) as ws:
        client = LiveClient(ws, answer)
        task = asyncio.create_task(client.run())
        try:
            yield client
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task


async def wait_until(predicate: Any, timeout: float, step: float = 0.01) -> bool:
    """Poll ``predicate()`` until true or ``timeout`` [s] passed; whether it became true."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        await asyncio.sleep(step)
    return bool(predicate())
