"""Deadline pacing of the 1 kHz loop (never ``sleep(dt)``, which drifts).

The caller runs a batch of steps as fast as it can, then calls :meth:`DeadlinePacer.wait`
with the number of steps it ran: the deadline moves on by that many periods (``due += steps *
dt``) and the pacer sleeps until it (coarse ``time.sleep``, then an optional short spin for
the last ``spin`` seconds). A batch that ends more than one period after its deadline is an
overrun; its steps are counted as overrun steps. Inside a batch the steps run up to ``batch
- 1`` periods early, never late: many concurrent sessions then wake the scheduler ``batch``
times less often, at the cost of up to ``batch`` ms of extra input latency. The clock and the
sleep function are injectable, so tests run 10 s of "real time" instantly.

A scheduler that steps several episodes in lockstep gives each its own pacer, started at the
round's deadline (``start(at=...)``), and after each episode's batch calls :meth:`account`,
which counts that batch's overrun without sleeping; one wait of the round's own pacer then
serves them all.
"""

from __future__ import annotations

import time
from collections.abc import Callable

#: Overrun bookkeeping keeps at most this many (end step, steps) entries (diagnostics).
MAX_OVERRUN_ENTRIES = 2000


class DeadlinePacer:
    """Keeps step k at wall time start + k*dt; counts overrun steps and the worst lag."""

    def __init__(
        self,
        dt: float,  # [s]
        spin: float = 0.0,  # [s]
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.dt = dt
        self.spin = spin
        self.clock = clock
        self.sleep = sleep
        self.overruns = 0  # [steps]
        self.steps = 0  # steps paced so far
        self.max_lag = 0.0  # [s]
        #: (steps paced when the late batch ended, its steps) of the first overruns
        self.overrun_batches: list[tuple[int, int]] = []
        self._due = 0.0

    @property
    def due(self) -> float:
        """The deadline of the steps paced so far (clock time) [s]."""
        return self._due

    def start(self, at: float | None = None) -> None:
        """Set the deadline of the next step to ``at`` (default now): at the start, after a
        pause, or to join a lockstep round whose deadline is ``at``."""
        self._due = self.clock() if at is None else at

    def account(self, steps: int) -> float:
        """``steps`` more steps are done: move the deadline on and count them as overrun
        steps if it passed more than one period ago; never sleeps. Returns the lag behind
        the deadline [s] (negative: early)."""
        self.steps += steps
        self._due += steps * self.dt
        now = self.clock()
        lag = now - self._due
        if lag > self.dt:
            self.overruns += steps
            if len(self.overrun_batches) < MAX_OVERRUN_ENTRIES:
                self.overrun_batches.append((self.steps, steps))
            self.max_lag = max(self.max_lag, lag)
            if lag > 0.1:  # far behind (paused process, debugger): re-anchor, don't sprint
                self._due = now
        return lag

    def wait(self, steps: int = 1) -> None:
        """``steps`` more steps are done: block until their deadline, or count them as
        overrun steps if that deadline passed more than one period ago."""
        lag = self.account(steps)
        if lag > self.dt:
            return
        remaining = -lag
        if remaining > self.spin:
            self.sleep(remaining - self.spin)
        while self.clock() < self._due:
            pass

    def overruns_per_second(self, seconds: int) -> tuple[int, ...]:
        """Overrun steps per second of run time (at least ``seconds`` bins; () if none)."""
        if not self.overrun_batches:
            return ()
        per_second = max(1, int(round(1.0 / self.dt)))
        bins = [0] * seconds
        for end, steps in self.overrun_batches:
            second = end // per_second
            bins.extend([0] * (second + 1 - len(bins)))
            bins[second] += steps
        return tuple(bins)
