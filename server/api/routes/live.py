"""``/api/sessions/{id}/live``: the session's live state over a WebSocket, and browser input.

Authentication: ``?token=<bearer token>``, the session cookie, or a first message
``{"type": "auth", "token": "..."}`` within 5 s (an empty ``?token=`` is no token). A foreign
``Origin`` is refused before the socket is accepted, whichever credential comes with it
(clients without an ``Origin``, i.e. programs, still need a credential). A socket for a
session the caller may not see is closed with 4404 whether or not the session exists (4401
for a bad token). The socket lives no longer than its token: at expiry it is closed with
4401, unless the client sent a fresh token of the same account first (``{"type": "auth",
"token": "..."}`` again renews it); it also closes with 4401 at once when the account's
log-in is revoked (deactivation, password change, log-out; see ``server.api.sockets``).

Server -> client: JSON frames at ``rate`` Hz (default 50, at least 30 while the worker
publishes): time, iteration, episode, x_e, x_r, handle positions, corrective and human
forces, the current iteration's via-points, status, overrun count. Latest value wins: each
connection has its own sender, so a slow client only delays itself, never the worker.

Client -> server: ``{"type": "force", "fx": N, "fy": N, "t": client time [s]}`` from the role
that owns a browser side (the session's patient for a browser patient, its therapist for a
browser therapist); ``{"type": "release"}`` clears it. The worker applies a force only while
it is younger than 250 ms and clamps it to 30 N; leaving or disconnecting clears it at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import math
import time
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from server.api.deps import SESSION_COOKIE
from server.api.sockets import (
    CLOSE_CODE,
    SocketCredential,
    SocketWatch,
    credential_valid,
    until_closed,
)
from server.db.crud.sessions import get_visible_session
from server.db.models import TherapySession, User
from server.security import token_account

router = APIRouter(tags=["live"])
AUTH_TIMEOUT = 5.0  # [s]
MAX_RATE = 100.0  # [Hz]


@router.websocket("/api/sessions/{session_id}/live")
async def live(websocket: WebSocket, session_id: int) -> None:
    """Stream the live state of one session; accept force input for owned browser sides."""
    app = websocket.app
    if not _origin_ok(websocket):  # every credential path: query, cookie, in-band auth
        await websocket.close(code=4403, reason="foreign origin")
        return
    await websocket.accept()
    token = _offered_token(websocket) or await _first_message_token(websocket)
    found = await run_in_threadpool(_authorize, app, token, session_id)
    if isinstance(found, int):
        await websocket.close(
            code=found, reason="not authenticated" if found == 4401 else "not found"
        )
        return
    user, row, credential = found
    with app.state.sockets.watch(user.id) as watch:
        await _serve(websocket, session_id, _owned_side(user, row), credential, watch)


async def _serve(
    websocket: WebSocket,
    session_id: int,
    side: str | None,
    credential: SocketCredential,
    watch: SocketWatch,
) -> None:
    """Send states and take inputs until the client leaves or the credential ends."""
    app = websocket.app
    rate = _rate(websocket.query_params.get("rate"))
    sender = asyncio.create_task(_send_states(websocket, app, session_id, rate))
    receiver = asyncio.create_task(_receive_inputs(websocket, app, session_id, side, credential))
    valid = functools.partial(credential_valid, app.state.session_factory, credential)
    closer = asyncio.create_task(until_closed(credential, watch, valid))
    tasks = (sender, receiver, closer)
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        ended = closer.done() and not closer.cancelled() and closer.exception() is None
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if side is not None:
            _release(app, session_id, side)
        if ended:
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await websocket.close(code=CLOSE_CODE, reason=closer.result())


def _renew(app: Any, credential: SocketCredential, token: Any) -> str | None:
    """Extend the socket's life with a fresh token of the same account; error text otherwise."""
    claims = app.state.tokens.decode(token) if isinstance(token, str) else None
    with app.state.session_factory() as db:
        user = token_account(db, claims)
    if claims is None or user is None or user.id != credential.user_id:
        return "auth needs a valid, unexpired token of the account that opened this socket"
    credential.expires_at = max(credential.expires_at, claims.expires_at)
    return None


def _offered_token(websocket: WebSocket) -> str | None:
    """The ``?token=`` value, else the session cookie; an empty token counts as none."""
    return websocket.query_params.get("token") or websocket.cookies.get(SESSION_COOKIE) or None


def _origin_ok(websocket: WebSocket) -> bool:
    origin = websocket.headers.get("origin")
    if origin is None:
        return True
    host = websocket.headers.get("host", "")
    allowed = {f"http://{host}", f"https://{host}", *websocket.app.state.settings.allowed_origins}
    return origin.rstrip("/") in allowed


async def _first_message_token(websocket: WebSocket) -> str | None:
    try:
        message = await asyncio.wait_for(websocket.receive_json(), AUTH_TIMEOUT)
    except (TimeoutError, WebSocketDisconnect, json.JSONDecodeError, KeyError, ValueError):
        return None
    if isinstance(message, dict) and message.get("type") == "auth":
        token = message.get("token")
        return token if isinstance(token, str) else None
    return None


def _authorize(
    app: Any, token: str | None, session_id: int
) -> tuple[User, TherapySession, SocketCredential] | int:
    """(user, session, credential) for a valid, unrevoked token, else a close code."""
    if not token:
        return 4401
    claims = app.state.tokens.decode(token)
    with app.state.session_factory() as db:
        user = token_account(db, claims)
        if claims is None or user is None:
            return 4401
        if user.role not in ("therapist", "patient"):
            return 4404
        row = get_visible_session(db, session_id, user)
        if row is None:
            return 4404
        db.expunge_all()
        return user, row, SocketCredential(user.id, claims.version, claims.expires_at)


def _owned_side(user: User, row: TherapySession) -> str | None:
    """The browser side this user may drive: the patient side for the session's patient,
    the therapist side for its therapist; None if that side is simulated."""
    if user.role == "patient" and row.patient_side.get("kind") == "browser":
        return "patient"
    if user.role == "therapist" and row.therapist_side.get("kind") == "browser":
        return "therapist"
    return None


def _rate(text: str | None) -> float:
    try:
        value = float(text) if text is not None else 50.0
    except ValueError:
        value = 50.0
    return min(max(value, 1.0), MAX_RATE) if math.isfinite(value) else 50.0


async def _send_states(websocket: WebSocket, app: Any, session_id: int, rate: float) -> None:
    period = 1.0 / rate
    last: Any = None
    next_due = time.monotonic()
    while True:
        snapshot = app.state.runner.latest_state(session_id)
        if snapshot is not None:
            state = snapshot.to_json()
        else:
            state = await run_in_threadpool(_stored_state, app, session_id)
        key = (state.get("time"), state.get("status"), state.get("episode"), state.get("phase"))
        if key != last:
            state["server_time"] = time.time()
            await websocket.send_text(json.dumps(state, allow_nan=False, default=_plain))
            last = key
        next_due += period
        await asyncio.sleep(max(0.0, next_due - time.monotonic()))


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def _stored_state(app: Any, session_id: int) -> dict[str, Any]:
    """Status and progress from the database while no worker is live."""
    with app.state.session_factory() as db:
        row = db.get(TherapySession, session_id)
        if row is None:
            return {"session_id": session_id, "status": "unknown"}
        return {
            "session_id": session_id,
            "status": row.status,
            "iteration": row.current_iteration,
            "episode": row.current_episode,
            "overruns": row.overrun_count,
            "live": False,
        }


async def _receive_inputs(
    websocket: WebSocket,
    app: Any,
    session_id: int,
    side: str | None,
    credential: SocketCredential,
) -> None:
    while True:
        try:
            message = await websocket.receive_json()
        except WebSocketDisconnect:
            return
        except (json.JSONDecodeError, ValueError, KeyError):
            await _error(websocket, "messages must be JSON objects")
            continue
        if isinstance(message, dict) and message.get("type") == "auth":
            reply = await run_in_threadpool(_renew, app, credential, message.get("token"))
        else:
            reply = _handle_input(app, session_id, side, message)
        if reply is not None:
            await _error(websocket, reply)


def _handle_input(app: Any, session_id: int, side: str | None, message: Any) -> str | None:
    """Apply one client message; returns an error text for the client, or None."""
    if not isinstance(message, dict) or message.get("type") not in ("force", "release", "auth"):
        return "unknown message; send {'type': 'force', 'fx', 'fy', 't'} or {'type': 'release'}"
    if message["type"] == "auth":
        return None
    if side is None:
        return "you do not drive a browser side of this session"
    if message["type"] == "release":
        _release(app, session_id, side)
        return None
    try:
        fx, fy, t = (float(message[k]) for k in ("fx", "fy", "t"))
    except (KeyError, TypeError, ValueError):
        return "force messages need numbers fx [N], fy [N] and t (client time) [s]"
    if not all(math.isfinite(v) for v in (fx, fy, t)):
        return "fx, fy and t must be finite numbers"
    try:
        app.state.runner.submit_human_input(session_id, side, (fx, fy), t)
    except Exception as exc:  # runner not live, etc.
        return f"input not applied: {exc}"
    return None


def _release(app: Any, session_id: int, side: str) -> None:
    clear = getattr(app.state.runner, "clear_human_input", None)
    if clear is not None:
        clear(session_id, side)


async def _error(websocket: WebSocket, text: str) -> None:
    with contextlib.suppress(Exception):
        await websocket.send_text(json.dumps({"type": "error", "detail": text}))
