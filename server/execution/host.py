"""The control worker's scheduler: several sessions stepped in lockstep by one process.

A worker holds up to ``n_slots`` sessions (``server.execution.slots``). Every round of BATCH =
20 steps (20 ms at 1 kHz) the host

1. advances each running real-time episode by the same batch and counts that episode's
   overrun right after its batch, with the episode's own DeadlinePacer started on the
   round's deadline: a batch that ends more than one period after the deadline overran, and
   its steps count in that episode's ``meta.overruns`` (the order of the episodes rotates
   every round, so no session is always last);
2. spends the rest of the round, up to MARGIN before its deadline, on everything else:
   boundary work (starting an episode, computing a start state, finishing an episode and
   sending its record), each only when its measured cost fits the slack left or after it
   waited MAX_DEFER rounds, then fast-paced episodes and approaches in chunks;
3. sleeps once until the deadline: one wake-up serves all its sessions.

Without a real-time episode it works in slices of SLICE seconds between checks of its orders
and its parent.

Isolation: an exception in one slot's work answers WorkerFailed for that slot only. Safety
stays per session: references are validated (Testbed), browser forces pass ExternalInput
(TTL, clamp), pause/stop/e-stop flags are seen at every batch end (20 steps), a paused
episode is held between batches, and when the parent (the web process) is gone, or on
SIGTERM, every arm the worker steps goes to the e-stop hold at once (:meth:`Host.fail_safe`);
the worker then runs the holds out and exits.
"""

from __future__ import annotations

import logging
import os
import queue
import time
import traceback
from collections.abc import Callable
from typing import Any

from control.loop import ESTOP_HOLD
from control.pacing import DeadlinePacer
from server.execution.messages import (
    WORKER,
    Prepare,
    Quit,
    Release,
    Reply,
    RunEpisode,
    WorkerFailed,
)
from server.execution.shared import SharedBlock
from server.execution.slots import Run, Slot, begin, finish

log = logging.getLogger("telerehab.worker")
DT = 0.001  # [s] control period (models/scene.xml)
BATCH = 20  # [steps] per round: the pacing batch and the publisher's flag-check period
MARGIN = 0.002  # [s] of each round left unused before its deadline (wake-up jitter)
SLICE = 0.02  # [s] of work between checks when no real-time episode runs
CHUNK = 50  # [steps] of a fast episode or an approach at a time
MAX_DEFER = 10  # [rounds] boundary work waits at most this long for enough slack
PARENT_CHECK = 0.02  # [s] longest wait for an order while idle (then the parent is checked)
Send = Callable[[int, Reply], None]
Inbox = queue.SimpleQueue[Any]


class Host:
    """Serves one worker's slots until Quit, the loss of its parent, or SIGTERM."""

    def __init__(
        self,
        inbox: Inbox,
        send: Send,
        blocks: list[SharedBlock],
        body_ids: tuple[int, ...],
        parent_pid: int,
        priority: Callable[[bool], None] = lambda realtime: None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.inbox, self.send, self.body_ids = inbox, send, body_ids
        self.slots = [Slot(i, block) for i, block in enumerate(blocks)]
        self.parent_pid, self.priority = parent_pid, priority
        self.now, self.sleep = clock, sleep  # injectable: tests run rounds in virtual time
        self.clock = self.pacer()  # the round's deadline
        self.ticking = False  # rounds on the clock (a real-time episode is running)
        self.serving = True
        self.orphaned = False  # the pipe to the parent closed
        self.terminate = False  # SIGTERM
        self.seen_alive = clock()  # last time the parent was seen alive [s]
        self.costs = {"begin": 0.01, "finish": 0.01}  # [s] measured, smoothed
        self.rotation = 0
        self.rounds = 0  # rounds on the clock so far (one wake-up each)
        self.hold_latency: float | None = None  # [s] set by the fail-safe

    def pacer(self) -> DeadlinePacer:
        """A deadline pacer on this host's clock."""
        return DeadlinePacer(DT, clock=self.now, sleep=self.sleep)

    # ------------------------------------------------------------------ main loop
    def serve(self) -> str:
        """Run until told to quit (returns "quit") or until the fail-safe ran (its cause)."""
        idle = False
        while self.serving:
            self._receive(PARENT_CHECK if idle else 0.0)
            cause = self._lost()
            if cause is not None:
                self.fail_safe(cause)
                return cause
            if any(_realtime(s.run) for s in self.slots):
                self._round()
                idle = False
            else:
                idle = not self._slice()
        return "quit"

    def _receive(self, wait: float) -> None:
        try:
            item = self.inbox.get(timeout=wait) if wait > 0 else self.inbox.get_nowait()
            while True:
                self._accept(item)
                item = self.inbox.get_nowait()
        except queue.Empty:
            return

    def _accept(self, item: Any) -> None:
        if item is None:  # the receiver thread saw the pipe close
            self.orphaned = True
            return
        slot, order = item
        if slot == WORKER and isinstance(order, Quit):
            self.serving = False
        elif isinstance(order, Release):
            self.slots[slot].clear(publish=False)  # the web side resets the block
        elif isinstance(order, Prepare | RunEpisode):
            self.slots[slot].pending = order
            self.slots[slot].waited = 0

    def _lost(self) -> str | None:
        """Why the worker must stop stepping now (parent gone, SIGTERM), or None."""
        if self.terminate:
            return "SIGTERM"
        if self.orphaned or os.getppid() != self.parent_pid:
            return "parent process gone"
        self.seen_alive = self.now()
        return None

    # ------------------------------------------------------------------ rounds
    def _round(self) -> None:
        """One batch of every real-time episode, the slack's work, one wait."""
        if not self.ticking:
            self.clock.start()
            self.ticking = True
            self.priority(True)
        self.rounds += 1
        due = self.clock.due + BATCH * DT
        for slot in self._rotated([s for s in self.slots if _realtime(s.run)]):
            self._batch(slot, due)
        self._slack(due - MARGIN)
        if not any(_realtime(s.run) for s in self.slots):
            self.ticking = False
            self.priority(False)
            return
        self.clock.wait(BATCH)

    def _rotated(self, slots: list[Slot]) -> list[Slot]:
        self.rotation += 1
        if not slots:
            return slots
        k = self.rotation % len(slots)
        return slots[k:] + slots[:k]

    def _batch(self, slot: Slot, due: float) -> None:
        """Advance one real-time episode by a batch and count its overrun against ``due``,
        the round's deadline (a pacer that re-anchored after a long stall joins the round's
        deadline again at its next batch)."""
        run = slot.run
        assert run is not None
        assert run.pacer is not None
        if self._held(slot, run):
            return
        if not run.joined:  # first batch, or first after a pause: on the round's deadline
            run.pacer.start(at=self.clock.due)
            run.joined = True
        before = run.stepper.steps
        try:
            run.stepper.advance(BATCH)
        except Exception as exc:
            self._fail(slot, exc)
            return
        steps = run.stepper.steps - before
        if steps:
            run.pacer.account(steps)
            run.stepper.status.overruns = run.pacer.overruns
            run.joined = abs(run.pacer.due - due) < 1e-6

    def _held(self, slot: Slot, run: Run) -> bool:
        """Whether a paused episode stays held this batch; a stop or e-stop raised while
        paused is obeyed at once (the e-stop's damping hold then runs)."""
        block = slot.block
        if not run.holdable or not block.flag("pause"):
            if run.paused:
                self._release(run)
            return False
        if block.flag("estop") or block.flag("stop"):
            run.stepper.command("estop" if block.flag("estop") else "stop")
            self._release(run)
            return False
        if not run.paused:
            run.paused, run.paused_at = True, self.now()
            block.write_phase("paused", run.order.iteration, run.order.episode)
        return True

    def _release(self, run: Run) -> None:
        """The run goes on after a hold: the samples from here ran later by the time held,
        and its pacer joins the round's deadline again."""
        if run.paused:
            run.stepper.note_hold(self.now() - run.paused_at)
        run.paused, run.joined = False, False

    # ------------------------------------------------------------------ the slack
    def _slice(self) -> bool:
        """Work for up to SLICE seconds without deadlines; False if there was nothing to do."""
        return self._slack(self.now() + SLICE)

    def _slack(self, until: float) -> bool:
        """Boundary work that fits before ``until``, then background stepping; whether any
        work was done."""
        worked = False
        for slot in self.slots:
            kind = slot.job
            if kind is None:
                continue
            late = self.now() + self.costs[kind] > until
            if self.ticking and slot.waited < MAX_DEFER and late:
                slot.waited += 1
                continue
            self._job(slot, kind)
            worked = True
        return self._background(until) or worked

    def _job(self, slot: Slot, kind: str) -> None:
        started = self.now()
        try:
            reply = begin(slot, self.body_ids, self.pacer) if kind == "begin" else finish(slot)
        except Exception as exc:
            self._fail(slot, exc)
            return
        if reply is not None:
            self.send(slot.index, reply)
        cost = self.now() - started
        self.costs[kind] = 0.8 * self.costs[kind] + 0.2 * cost

    def _background(self, until: float) -> bool:
        """Fast-paced episodes and approaches, CHUNK steps each in turn, until ``until``."""
        worked = False
        while self.now() < until:
            runs = [s for s in self.slots if _background(s.run)]
            progressed = False
            for slot in runs:
                if self.now() >= until:
                    break
                progressed |= self._chunk(slot)
            if not progressed:
                break
            worked = True
        return worked

    def _chunk(self, slot: Slot) -> bool:
        run = slot.run
        assert run is not None
        if self._held(slot, run):
            return False
        try:
            run.stepper.advance(CHUNK)
        except Exception as exc:
            self._fail(slot, exc)
        return True

    def _fail(self, slot: Slot, exc: Exception) -> None:
        """One slot's work raised: answer WorkerFailed for it alone, drop its work."""
        text = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"
        log.error("slot %s failed: %s", slot.index, text.splitlines()[0])
        slot.clear()
        self.send(slot.index, WorkerFailed(text))

    # ------------------------------------------------------------------ fail-safe
    def fail_safe(self, cause: str) -> float:
        """Every run to the e-stop hold at once (damping only, set-points frozen), the holds
        run out on the clock; returns the seconds from the last time the parent was seen
        alive to the hold (logged)."""
        runs = [s.run for s in self.slots if s.run is not None and not s.run.stepper.done]
        for run in runs:
            run.stepper.command("estop")
        latency = self.now() - self.seen_alive
        self.hold_latency = latency
        log.warning(
            "%s: %d arm pair(s) in the e-stop hold %.1f ms after the parent was last seen",
            cause,
            len(runs),
            1e3 * latency,
            extra={"fields": {"cause": cause, "held": len(runs), "hold_latency_s": latency}},
        )
        _run_out(runs, self.pacer(), self.now)
        return latency


def _realtime(run: Run | None) -> bool:
    return run is not None and run.realtime and not run.stepper.done


def _background(run: Run | None) -> bool:
    return run is not None and not run.realtime and not run.stepper.done


def _run_out(runs: list[Run], pacer: DeadlinePacer, now: Callable[[], float]) -> None:
    """Step the e-stop holds to their end (at most ESTOP_HOLD), paced by deadline."""
    pacer.start()
    ends = now() + 2 * ESTOP_HOLD + 1.0  # a bound even if stepping fails
    while any(not r.stepper.done for r in runs) and now() < ends:
        for run in runs:
            if not run.stepper.done:
                try:
                    run.stepper.advance(BATCH)
                except Exception:
                    run.stepper.command("stop")
        pacer.wait(BATCH)
