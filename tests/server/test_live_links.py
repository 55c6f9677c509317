"""The live socket's link protocol (issue 13) over a real server and the NullRunner.

* the server sends heartbeats (``ping``); a client that answers (``pong``) is judged and
  every frame carries its ``link`` and the session's ``links``;
* a drag message that echoes the frame it was reacting to reaches the runner with that
  worker sample time; a view older than ``link_max_view_age`` is refused, with a reason.
"""

from __future__ import annotations

import asyncio
import json
import math
from typing import Any

import numpy as np
import pytest
import websockets

from control.state import LiveFrame
from server.runner import LiveState, NullRunner
from tests.server.server_testkit import LiveServer, session_body
from tests.web.rawclient import in_thread


def _frame(t: float) -> LiveFrame:
    zero = (0.0, 0.0)
    return LiveFrame(
        t, 0, 1, "running", "episode", zero, zero, (0, 0, 0), (0, 0, 0), zero, zero, zero, zero,
        np.zeros((0, 7)),
    )  # fmt: skip


def _browser_therapist_session(live: LiveServer) -> int:
    live.add_user("ther-l", "therapist")
    patient = live.add_patient("ther-l", "LINK-1")
    body = session_body(patient, therapist={"kind": "browser"}, pace="realtime")
    response = live.as_user("ther-l").post("/api/sessions", json=body)
    assert response.status_code == 201, response.text
    sid = int(response.json()["id"])
    runner = live.runner
    assert isinstance(runner, NullRunner)
    runner.states[sid] = LiveState(sid, "running", "proposed", _frame(2.0))
    return sid


async def _session(url: str, origin: str, script: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Answer heartbeats for a while, send ``script``, and return every frame received."""
    frames: list[dict[str, Any]] = []
    async with websockets.connect(url, additional_headers={"Origin": origin}) as ws:
        deadline = asyncio.get_running_loop().time() + 2.0
        sent = False
        while asyncio.get_running_loop().time() < deadline:
            try:
                message = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
            except TimeoutError:
                continue
            if message.get("type") == "ping":
                await ws.send(json.dumps({"type": "pong", "id": message["id"]}))
                continue
            frames.append(message)
            if not sent and any(f.get("link", {}).get("state") == "good" for f in frames):
                for m in script:
                    await ws.send(json.dumps(m))
                sent = True
    return frames


def _run(live: LiveServer, sid: int, script: list[dict[str, Any]]) -> list[dict[str, Any]]:
    token = live.login("ther-l")
    url = f"{live.base_url.replace('http', 'ws')}/api/sessions/{sid}/live?token={token}"
    return in_thread(lambda: _session(url, live.base_url, script))


def _force(seen_time: float | None) -> dict[str, Any]:
    message: dict[str, Any] = {"type": "force", "fx": 12.0, "fy": 0.0, "t": 0.0}
    if seen_time is not None:
        message["seen"] = {"iteration": 0, "episode": 1, "time": seen_time}
    return message


@pytest.mark.timeout(60)
def test_an_answering_client_is_judged_good_and_every_frame_carries_the_links(
    live: LiveServer,
) -> None:
    sid = _browser_therapist_session(live)
    frames = _run(live, sid, [])
    states = [f["link"]["state"] for f in frames]
    assert states[0] == "unknown", states
    assert "good" in states, states
    good = next(f for f in frames if f["link"]["state"] == "good")
    assert good["link"]["rtt_ms"] is not None
    assert good["link"]["rtt_ms"] >= 0.0
    assert [(x["role"], x["channel"]) for x in good["links"]] == [("therapist", "dashboard")]


@pytest.mark.timeout(60)
def test_a_drag_reaches_the_runner_with_the_echoed_sample_time(live: LiveServer) -> None:
    sid = _browser_therapist_session(live)
    _run(live, sid, [_force(1.8)])
    runner = live.runner
    assert isinstance(runner, NullRunner)
    assert [side for _, side, _, _ in runner.inputs] == ["therapist"]
    assert runner.seen == [pytest.approx(1.8)]


@pytest.mark.timeout(60)
def test_a_drag_reacting_to_a_too_old_view_is_refused_and_not_applied(live: LiveServer) -> None:
    sid = _browser_therapist_session(live)  # the worker is at 2.0 s; the bound is 1 s
    frames = _run(live, sid, [_force(0.5)])
    runner = live.runner
    assert isinstance(runner, NullRunner)
    assert runner.inputs == []
    errors = [f.get("detail", "") for f in frames if f.get("type") == "error"]
    assert any("old" in e for e in errors), frames[-3:]


@pytest.mark.timeout(60)
def test_a_drag_without_an_echo_is_placed_at_the_servers_estimate(live: LiveServer) -> None:
    sid = _browser_therapist_session(live)
    _run(live, sid, [_force(None)])
    runner = live.runner
    assert isinstance(runner, NullRunner)
    (seen,) = runner.seen  # the frame sent one round trip ago: the only one there is
    assert math.isfinite(seen)
    assert seen == pytest.approx(2.0)
