"""The seam between the REST layer and session execution.

The web process validates a lifecycle request, commits the new status, then calls the
runner held on ``app.state.runner``. The real runner is the session manager with its control
worker processes (``server.execution.manager.SessionManager``, the default of ``create_app``);
``create_app(settings, runner_factory=...)`` replaces it, e.g. with ``NullRunner``, which
records the calls and moves nothing (the REST tests).

Contract for implementations:

* Methods are called from FastAPI's worker threads (sync routes): be thread-safe and return
  quickly (enqueue work; never step physics or fit policies in the caller's thread).
* The session's new status is already committed when ``start/pause/resume/stop/estop`` is
  called. Report later changes (completed, faulted, progress, episodes) through the crud
  functions in ``server.db.crud`` with a session from ``RunnerContext.session_factory``.
* Raise ``RunnerError`` when the command could not be delivered; the route then marks the
  session ``faulted`` with the message and answers 503.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, runtime_checkable

from sqlalchemy.orm import Session, sessionmaker

from control.state import LiveFrame
from control.types import Side
from server.settings import Settings


@dataclass(frozen=True)
class LiveViaPoint:
    """A via-point of the reference in use, as the live views list it."""

    t: float  # [s] time on the reference
    x: tuple[float, float]  # [m] planar position, patient base frame
    source: str  # therapist | skill


@dataclass(frozen=True)
class LiveState:
    """A live session's newest snapshot: the worker's latest sample and the driver's context."""

    session_id: int
    status: str  # the driver's view of the session status (running, paused, ...)
    method: str
    frame: LiveFrame
    via_points: tuple[LiveViaPoint, ...] = ()
    alive: bool = True  # whether the session's driver thread still runs
    error: str | None = None  # why the session faulted, if it did

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the live socket and ``GET .../state``: the frame's fields, then
        the session's (``status`` is the driver's)."""
        return {
            **self.frame.to_json(),
            "session_id": self.session_id,
            "status": self.status,
            "method": self.method,
            "via_points": [asdict(v) for v in self.via_points],
            "alive": self.alive,
            "error": self.error,
        }


class RunnerError(Exception):
    """The runner could not carry out a command (message is shown to the caller)."""


@runtime_checkable
class SessionRunner(Protocol):
    """What the web process needs from session execution."""

    def start(self, session_id: int) -> None:
        """Begin iteration 0 of a ``created`` session (status is already ``running``)."""

    def pause(self, session_id: int) -> None:
        """Hold at the end of the current episode or at once (damping hold)."""

    def resume(self, session_id: int) -> None:
        """Continue a paused session, or an ``interrupted`` one from its last completed
        iteration (read ``current_iteration`` and the stored iterations)."""

    def stop(self, session_id: int) -> None:
        """End the session in a controlled way; stored episodes stay."""

    def estop(self, session_id: int) -> None:
        """Halt motion at once: zero corrective force, damping hold, then end the session."""

    def submit_human_input(
        self,
        session_id: int,
        side: Side,
        force_xy: tuple[float, float],
        client_time: float,
        seen: float = math.nan,
    ) -> None:
        """A browser human's force on one handle [N], with the client's clock [s] (kept for
        the record, never compared) and ``seen``: the worker sample time [s] of the frame
        they were looking at (NaN: unknown; see ``server.links.perceived``)."""

    def latest_state(self, session_id: int) -> LiveState | None:
        """The newest live snapshot, or ``None`` when the session is not live."""

    def begin_shutdown(self) -> None:
        """Start stopping every live session now (they become ``interrupted``); returns at
        once: ``telerehab serve`` calls it from its SIGTERM/SIGINT handler."""

    def shutdown(self) -> None:
        """Stop every live session (``interrupted``) and the workers; called once when the
        app shuts down."""


@dataclass(frozen=True)
class RunnerContext:
    """What a runner factory receives when the app starts."""

    settings: Settings
    session_factory: sessionmaker[Session]


RunnerFactory = Callable[[RunnerContext], SessionRunner]


@dataclass
class NullRunner:
    """A runner that records every call and does nothing else (tests, REST-only use)."""

    calls: list[tuple[str, int]] = field(default_factory=list)
    states: dict[int, LiveState] = field(default_factory=dict)
    inputs: list[tuple[int, Side, tuple[float, float], float]] = field(default_factory=list)
    seen: list[float] = field(default_factory=list)  # each input's perceived time [s]
    fail_on: set[str] = field(default_factory=set)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def _record(self, name: str, session_id: int) -> None:
        with self._lock:
            self.calls.append((name, session_id))
        if name in self.fail_on:
            raise RunnerError(f"NullRunner was told to fail on {name}")

    def start(self, session_id: int) -> None:
        self._record("start", session_id)

    def pause(self, session_id: int) -> None:
        self._record("pause", session_id)

    def resume(self, session_id: int) -> None:
        self._record("resume", session_id)

    def stop(self, session_id: int) -> None:
        self._record("stop", session_id)

    def estop(self, session_id: int) -> None:
        self._record("estop", session_id)

    def submit_human_input(
        self,
        session_id: int,
        side: Side,
        force_xy: tuple[float, float],
        client_time: float,
        seen: float = math.nan,
    ) -> None:
        with self._lock:
            self.inputs.append((session_id, side, force_xy, client_time))
            self.seen.append(seen)

    def latest_state(self, session_id: int) -> LiveState | None:
        with self._lock:
            return self.states.get(session_id)

    def begin_shutdown(self) -> None:
        """Nothing runs, nothing to stop."""

    def shutdown(self) -> None:
        """Nothing to stop."""
