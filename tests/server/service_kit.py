"""Running the real service (SessionManager + control workers) on loopback for tests."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import httpx

from server.app import create_app
from server.bench.local import serve_in_thread
from server.execution.manager import SessionManager
from server.execution.skill_fitting import fit_skill_from_sessions
from server.settings import Settings
from tests.server.server_testkit import LiveServer
from tests.server.server_testkit import session_body as base_session_body

SHORT_TRIANGLE = {"corners": [[0.40, -0.15], [0.65, 0.0], [0.40, 0.15]], "duration": 4.0}
FINAL = ("completed", "stopped", "faulted")


@contextmanager
def run_service(settings: Settings) -> Iterator[LiveServer]:
    """``create_app`` with the real session manager and skill fitter, under uvicorn."""
    app = create_app(settings, runner_factory=SessionManager, skill_fitter=fit_skill_from_sessions)
    with serve_in_thread(app, name="uvicorn-service") as base:
        yield LiveServer(base_url=base, app=app, runner=app.state.runner)


def manager(live: LiveServer) -> SessionManager:
    runner = live.app.state.runner
    assert isinstance(runner, SessionManager)
    return runner


def wait_driver_ended(runner: SessionManager, session_id: int, timeout: float = 60.0) -> None:
    """Until the session's driver has ended and the manager forgot it (slot handed back)."""
    deadline = time.monotonic() + timeout
    while session_id in runner.drivers:
        assert time.monotonic() < deadline, f"session {session_id} still has a driver"
        time.sleep(0.05)


def new_patient(client: httpx.Client, code: str) -> int:
    """A record of the client's therapist (link a log-in with ``LiveServer.add_patient``)."""
    response = client.post("/api/patients", json={"code": code})
    assert response.status_code == 201, response.text
    return int(response.json()["id"])


def session_body(patient_id: int, **overrides: Any) -> dict[str, Any]:
    """The test kit's fast session, on the short triangle with 2 x 2 episodes."""
    short = {"task": SHORT_TRIANGLE, "patient": {"kind": "simulated", "seed": 3}, "episodes": 2}
    return base_session_body(patient_id, **{**short, **overrides})


def create_and_start(client: httpx.Client, body: dict[str, Any]) -> int:
    response = client.post("/api/sessions", json=body)
    assert response.status_code == 201, response.text
    session_id = int(response.json()["id"])
    started = client.post(f"/api/sessions/{session_id}/start")
    assert started.status_code == 200, started.text
    return session_id


def wait_for(
    client: httpx.Client,
    session_id: int,
    predicate: Callable[[dict[str, Any]], bool],
    timeout: float = 180.0,
) -> dict[str, Any]:
    """Poll the session until ``predicate(session_json)`` holds; returns the last JSON."""
    deadline = time.monotonic() + timeout
    while True:
        state: dict[str, Any] = client.get(f"/api/sessions/{session_id}").json()
        if predicate(state):
            return state
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out; last state {state}")
        time.sleep(0.25)
