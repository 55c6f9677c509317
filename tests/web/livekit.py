"""A live uvicorn server with the *real* session manager (control worker processes), for the
streaming and browser tests. Worker processes use the spawn start method: pytest is fine."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from server.app import create_app
from server.bench.local import serve_in_thread
from server.execution.manager import SessionManager
from server.execution.skill_fitting import fit_skill_from_sessions

SHORT_TASK = {"corners": [[0.4, -0.15], [0.65, 0.0], [0.4, 0.15]], "duration": 4.0}


@contextmanager
def real_server(data_dir: Path) -> Iterator[Any]:
    """``LiveServer`` (see tests/server/server_testkit.py) over the real SessionManager."""
    from tests.server.server_testkit import LiveServer, make_settings

    app = create_app(
        make_settings(data_dir, None),
        runner_factory=SessionManager,
        skill_fitter=fit_skill_from_sessions,
    )
    with serve_in_thread(app, name="uvicorn-web-test") as base:
        yield LiveServer(base_url=base, app=app, runner=app.state.runner)


def session_body(patient_id: int, **changes: Any) -> dict[str, Any]:
    """A short real-time session (4 s per episode) with simulated humans."""
    from tests.server.server_testkit import session_body as base_session_body

    short = {
        "task": SHORT_TASK,
        "patient": {"kind": "simulated", "seed": 3},
        "iterations": 1,
        "episodes": 4,
        "pace": "realtime",
    }
    return base_session_body(patient_id, **{**short, **changes})


def wait_for_phase(manager: Any, sid: int, phase: str = "episode", timeout: float = 60.0) -> None:
    """Until the session's worker publishes ``phase`` (spawning a worker takes seconds)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = manager.frame(sid)
        if frame is not None and frame.phase == phase:
            return
        time.sleep(0.1)
    raise AssertionError(f"session {sid} never reached phase {phase!r}")
