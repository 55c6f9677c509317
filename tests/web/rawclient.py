"""Raw viser clients for tests: asyncio in a worker thread (Playwright's sync API may own the
main thread's loop), the messages a browser would send, and refusal details."""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

import msgspec
import websockets
from websockets.typing import Origin, Subprotocol

from server.bench.wire import decode_window
from web import SUBPROTOCOL

T = TypeVar("T")


def encode_client_message(message: dict[str, Any]) -> bytes:
    """A client -> server message of viser's protocol (plain msgpack with a ``type`` key)."""
    return msgspec.msgpack.encode(message)


def in_thread(make: Callable[[], Coroutine[Any, Any, T]], timeout: float = 60.0) -> T:
    """Run ``asyncio.run(make())`` in a fresh thread and return its result (or raise)."""
    results: list[T] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            results.append(asyncio.run(make()))
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise TimeoutError(f"async client still running after {timeout} s")
    if errors:
        raise errors[0]
    return results[0]


def connect(url: str, origin: str | None = None, headers: dict[str, str] | None = None) -> Any:
    return websockets.connect(
        url,
        subprotocols=[Subprotocol(SUBPROTOCOL)],
        origin=None if origin is None else Origin(origin),
        additional_headers=headers or {},
        max_size=None,
        open_timeout=15,
    )


def refusal(url: str, origin: str | None = None) -> tuple[int, str]:
    """(HTTP status, detail) with which the handshake to ``url`` was refused."""

    async def attempt() -> tuple[int, str]:
        try:
            async with connect(url, origin):
                return (101, "accepted")
        except websockets.InvalidStatus as exc:
            body = exc.response.body or b"{}"
            return (exc.response.status_code, json.loads(body).get("detail", ""))

    return in_thread(attempt)


CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [1.5, 0.0, 1.5],
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 500,
    "image_width": 800,
    "look_at": [0.4, 0.0, 0.4],
    "up_direction": [0.0, 0.0, 1.0],
}


def drag(phase: str, name: str, start: tuple[float, ...], end: tuple[float, ...]) -> bytes:
    """A browser's SceneNodeDragMessage for the left button, no modifier."""
    return encode_client_message(
        {
            "type": "SceneNodeDragMessage",
            "phase": phase,
            "name": name,
            "instance_index": None,
            "start_position": list(start),
            "start_screen_pos": [100.0, 100.0],
            "end_position": list(end),
            "end_screen_pos": [120.0, 90.0],
            "button": "left",
            "modifier": None,
            "owner": "",
        }
    )


async def drag_session(
    url: str, name: str, grab: tuple[float, float, float], pull: tuple[float, float, float]
) -> int:
    """Connect like a browser, drag ``name`` from ``grab`` to ``pull`` and release; returns
    the number of windows received (the stream kept flowing)."""
    windows = 0
    async with connect(url) as ws:
        await ws.send(encode_client_message(CAMERA))
        windows += await _read(ws, 0.6)
        await ws.send(drag("start", name, grab, pull))
        for _ in range(3):
            await ws.send(drag("update", name, grab, pull))
            windows += await _read(ws, 0.1)
        await ws.send(drag("end", name, grab, pull))
        windows += await _read(ws, 0.4)
    return windows


async def _read(ws: Any, seconds: float) -> int:
    count, loop = 0, asyncio.get_running_loop()
    end = loop.time() + seconds
    while (left := end - loop.time()) > 0:
        try:
            raw = await asyncio.wait_for(ws.recv(), left)
        except TimeoutError:
            break
        if isinstance(raw, bytes):
            decode_window(raw)
            count += 1
    return count


async def drag_and_vanish(
    url: str, name: str, grab: tuple[float, float, float], pull: tuple[float, float, float]
) -> None:
    """Start a drag and drop the connection without ever sending 'end'."""
    async with connect(url) as ws:
        await ws.send(encode_client_message(CAMERA))
        await _read(ws, 0.6)
        await ws.send(drag("start", name, grab, pull))
        await ws.send(drag("update", name, grab, pull))
        await _read(ws, 0.3)


HEARTBEAT = "LocalStorageGetItemRequestMessage"  # the views' heartbeat (web/liveness.py)


async def answer_heartbeats(ws: Any, seconds: float) -> int:
    """Read windows for ``seconds`` and answer the view's heartbeats as a browser's viser
    client does; returns how many were answered."""
    answered, loop = 0, asyncio.get_running_loop()
    end = loop.time() + seconds
    while (left := end - loop.time()) > 0:
        try:
            raw = await asyncio.wait_for(ws.recv(), left)
        except TimeoutError:
            break
        if not isinstance(raw, bytes):
            continue
        for message in decode_window(raw).messages:
            if message.get("type") == HEARTBEAT:
                reply = {
                    "type": "LocalStorageGetItemResponseMessage",
                    "value": None,
                    "error": None,
                    "request_uuid": message["request_uuid"],
                }
                await ws.send(encode_client_message(reply))
                answered += 1
    return answered
