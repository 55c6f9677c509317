"""Deadline pacing of the 1 kHz loop (never ``sleep(dt)``, which drifts).

``due += dt`` each step; sleep until ``due`` (coarse ``time.sleep`` then an optional short
spin for the last ``spin`` seconds); a step that starts more than one period after its
deadline counts as an overrun. ``batch`` > 1 sleeps only every ``batch`` steps (the steps in
between run up to ``batch - 1`` periods early, never late): many concurrent sessions then
wake the scheduler ``batch`` times less often, at the cost of up to ``batch`` ms of extra
input latency. ``fast`` pacing does nothing (as fast as possible). The clock and the sleep
function are injectable, so tests run 10 s of "real time" instantly.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class DeadlinePacer:
    """Keeps step k at wall time start + k*dt; counts overruns and the worst lag."""

    def __init__(
        self,
        dt: float,
        realtime: bool = True,
        spin: float = 0.0,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        batch: int = 1,
    ) -> None:
        self.dt = dt
        self.batch = max(1, int(batch))
        self.realtime = realtime
        self.spin = spin
        self.clock = clock
        self.sleep = sleep
        self.overruns = 0
        self.steps = 0
        self.max_lag = 0.0  # [s]
        self.overrun_steps: list[int] = []  # first 2000 overrun step indices (diagnostics)
        self._due = 0.0

    def start(self) -> None:
        """Set the deadline of the first step to now."""
        self._due = self.clock()

    def wait(self) -> None:
        """Block until the next step's deadline; count it as an overrun if already late."""
        self.steps += 1
        if not self.realtime:
            return
        self._due += self.dt
        now = self.clock()
        lag = now - self._due
        if lag > self.dt:
            self.overruns += 1
            if len(self.overrun_steps) < 2000:
                self.overrun_steps.append(self.steps)
            self.max_lag = max(self.max_lag, lag)
            if lag > 0.1:  # far behind (paused process, debugger): re-anchor, don't sprint
                self._due = now
            return
        if self.steps % self.batch:
            return  # ahead of the clock by less than one batch: keep going
        remaining = self._due - now
        if remaining > self.spin:
            self.sleep(remaining - self.spin)
        while self.clock() < self._due:
            pass

    def shift(self, seconds: float) -> None:
        """Move the deadline (e.g. after a pause) so the loop does not try to catch up."""
        self._due += seconds

    @property
    def overrun_fraction(self) -> float:
        """Overruns per step so far [-]."""
        return self.overruns / self.steps if self.steps else 0.0
