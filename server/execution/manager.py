"""The session manager: the real :class:`server.runner.SessionRunner`.

One :class:`SessionDriver` thread plus one control worker process per live session. The
routes have already validated and committed the transition when these methods run; they
only deliver the command (quickly, from any thread).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from control.state import LiveFrame
from server.execution.driver import SessionDriver
from server.execution.shared import SharedBlock
from server.runner import LiveState, RunnerContext, RunnerError, Side

ViewHook = Callable[[int, "SessionDriver | None"], None]


def _body_count() -> int:
    from control.scene import load_scene, scene_geometry

    return len(scene_geometry(load_scene()).body_ids)


class SessionManager:
    """Starts, commands and observes the control workers of live sessions."""

    def __init__(self, context: RunnerContext) -> None:
        self.context = context
        self.drivers: dict[int, SessionDriver] = {}
        self._lock = threading.Lock()
        self._n_bodies: int | None = None
        self.on_driver: list[ViewHook] = []  # called with (session_id, driver|None) on start/end

    @property
    def n_bodies(self) -> int:
        """Rows of the body-pose block (the scene's visual bodies)."""
        if self._n_bodies is None:
            self._n_bodies = _body_count()
        return self._n_bodies

    # ------------------------------------------------------------ lifecycle
    def start(self, session_id: int) -> None:
        """Begin (or, after an interruption, continue) a session in a new worker."""
        with self._lock:
            current = self.drivers.get(session_id)
            if current is not None and current.is_alive():
                raise RunnerError(f"session {session_id} already has a running worker")
            driver = SessionDriver(session_id, self.context, SharedBlock(self.n_bodies))
            self.drivers[session_id] = driver
        driver.start()
        for hook in self.on_driver:
            hook(session_id, driver)

    def pause(self, session_id: int) -> None:
        self._driver(session_id).command("pause")

    def resume(self, session_id: int) -> None:
        driver = self.drivers.get(session_id)
        if driver is None or not driver.is_alive():
            self.start(session_id)  # interrupted: continue from the stored data
            return
        driver.command("resume")

    def stop(self, session_id: int) -> None:
        driver = self.drivers.get(session_id)
        if driver is not None:
            driver.command("stop")

    def estop(self, session_id: int) -> None:
        driver = self.drivers.get(session_id)
        if driver is not None:
            driver.command("estop")

    def _driver(self, session_id: int) -> SessionDriver:
        driver = self.drivers.get(session_id)
        if driver is None or not driver.is_alive():
            raise RunnerError(f"session {session_id} has no running control worker")
        return driver

    # ------------------------------------------------------------ live data
    def submit_human_input(
        self,
        session_id: int,
        side: Side,
        force_xy: tuple[float, float],
        client_time: float,
        seen: float = math.nan,
    ) -> None:
        """Write a browser human's force; the worker applies it only while fresh (TTL).
        ``seen``: the worker sample time [s] of the frame they were looking at (NaN: unknown)."""
        driver = self._driver(session_id)
        fx, fy = (float(v) for v in force_xy)
        if not (math.isfinite(fx) and math.isfinite(fy)):
            raise RunnerError("force must be finite numbers [N]")
        buf = driver.block.patient_input if side == "patient" else driver.block.therapist_input
        buf[3] = -math.inf
        buf[0:3] = (fx, fy, 0.0)
        buf[4] = seen
        buf[3] = time.monotonic()  # received now: the TTL runs from the server's clock

    def clear_human_input(self, session_id: int, side: Side) -> None:
        """Release a side's browser force at once (mouse up, page left, disconnect)."""
        driver = self.drivers.get(session_id)
        if driver is not None:
            buf = driver.block.patient_input if side == "patient" else driver.block.therapist_input
            buf[3] = -math.inf
            buf[0:3] = 0.0

    def frame(self, session_id: int) -> LiveFrame | None:
        """The latest live frame of a session (None when it has no worker)."""
        driver = self.drivers.get(session_id)
        if driver is None:
            return None
        return driver.block.read(driver.status)

    def latest_state(self, session_id: int) -> LiveState | None:
        """The worker's latest sample plus the driver's context."""
        driver = self.drivers.get(session_id)
        frame = self.frame(session_id)
        if driver is None or frame is None:
            return None
        return LiveState(
            session_id=session_id,
            status=driver.status,
            method=driver.method,
            frame=frame,
            via_points=driver.via_points,
            alive=driver.is_alive(),
            error=driver.error,
        )

    def shutdown(self) -> None:
        """Stop every worker (controlled stop); called when the app shuts down."""
        for driver in list(self.drivers.values()):
            if driver.is_alive():
                driver.block.set_flag("stop", True)
        for driver in list(self.drivers.values()):
            driver.join(5.0)
