"""One running session: a thread in the web process that drives its control worker.

The driver owns the session's :class:`TherapyLoop` (Algorithm 1) and its worker process. It
sends one episode at a time, commits each finished episode before the next starts, runs the
policy update between iterations in this thread (never on the event loop), and reports
completion or a fault. An episode cut short by a stop or e-stop is stored as a *partial*
record (no metrics, not in the policy update); each episode's safety-limit events and each
fault become incidents (``server.execution.incidents``), faults with a stable reason code
and message (``server.sessions.reasons``; the raw error goes to the log only). The worker
steps physics; this thread never does.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import threading
from dataclasses import replace
from typing import Any, TypeVar

import numpy as np

from control.record import EpisodeRecord
from control.state import CorrectionNote, IterationOverlay
from server.db.crud.incidents import IncidentDraft
from server.db.crud.sessions import get_session, set_session_status, update_progress
from server.db.models import SkillModel
from server.execution import incidents
from server.execution.incidents import reference_rejected, safety_incidents
from server.execution.persist import (
    BrowserSides,
    plan_for,
    restore,
    store_episode,
    store_incidents,
    store_iteration,
)
from server.execution.shared import SharedBlock
from server.execution.worker import (
    AppliedLimits,
    EpisodeDone,
    EpisodeOrder,
    Order,
    Prepare,
    Prepared,
    Quit,
    Ready,
    Reply,
    RunEpisode,
    WorkerFailed,
    worker_main,
)
from server.runner import LiveViaPoint, RunnerContext
from server.sessions import reasons
from server.sessions.reasons import Reason
from server.sessions.state_machine import Status
from server.therapy.algorithm import EpisodeRequest, IterationResult, TherapyLoop

log = logging.getLogger("telerehab.driver")
SPAWN = mp.get_context("spawn")
POLL = 0.05  # [s] how often the driver checks the worker while it runs an episode
R = TypeVar("R", bound=Prepared | EpisodeDone)


class WorkerDied(Exception):
    """The control worker process exited unexpectedly."""


class WorkerError(Exception):
    """The control worker reported an error (its text: exception and traceback)."""


class SessionDriver(threading.Thread):
    """Runs one session to its end (completed, stopped or faulted)."""

    def __init__(self, session_id: int, context: RunnerContext, block: SharedBlock) -> None:
        super().__init__(name=f"session-{session_id}", daemon=True)
        self.session_id = session_id
        self.context = context
        self.block = block
        self.status = Status.RUNNING.value
        self.method = ""
        self.pace = "fast"
        self.overlay: IterationOverlay | None = None
        self.via_points: tuple[LiveViaPoint, ...] = ()
        self.worker: Any = None
        self.error: str | None = None
        self._wake = threading.Event()
        self.worker_ready = threading.Event()  # set once the control worker has loaded
        self.overruns_total = 0
        self.last_overruns = 0

    # ------------------------------------------------------------ commands (any thread)
    def command(self, name: str) -> None:
        """pause | resume | stop | estop, forwarded to the worker through the flags."""
        if name == "resume":
            self.block.set_flag("pause", False)
            self.status = Status.RUNNING.value
        elif name == "pause":
            self.block.set_flag("pause", True)
            self.status = Status.PAUSED.value
        else:
            self.block.set_flag(name, True)
            self.status = Status.STOPPED.value
        self._wake.set()

    @property
    def ending(self) -> bool:
        """True once stop or e-stop was requested."""
        return self.block.flag("stop") or self.block.flag("estop")

    # ------------------------------------------------------------ the thread
    def run(self) -> None:
        try:
            loop, sides = self._setup()
            self._start_worker()
            self._drive(loop, sides)
        except WorkerDied as exc:
            log.error("session %s: control worker died (%s)", self.session_id, exc)
            self._fault(reasons.WORKER_DIED, "worker")
        except WorkerError as exc:
            log.error("session %s: control worker error: %s", self.session_id, exc)
            self._fault(reasons.classify_worker_error(str(exc)), "worker")
        except Exception as exc:
            log.exception("session %s failed", self.session_id)
            self._fault(reasons.classify(exc), "system")
        finally:
            self._stop_worker()

    def _setup(self) -> tuple[TherapyLoop, BrowserSides]:
        with self.context.session_factory() as db:
            row = get_session(db, self.session_id)
            skill = db.get(SkillModel, row.skill_id) if row.skill_id else None
            plan = plan_for(row, skill)
            self.method, self.pace = row.method, row.pace
            sides = BrowserSides.of(row)
            loop = TherapyLoop(plan)
            restore(db, self.session_id, loop)
        self._set_overlay(loop, None)
        return loop, sides

    def _drive(self, loop: TherapyLoop, sides: BrowserSides) -> None:
        self._prepare(loop, sides)
        while not loop.done:
            self._hold_while_paused()
            if self.ending:
                return
            request = loop.next_episode()
            if request is None:
                self._update(loop)
                continue
            self._progress(request.iteration, request.episode)
            record, partial, limits = self._run_episode(self._order(loop, request, sides))
            where = (request.iteration, request.episode)
            drafts = safety_incidents(record.arrays(), record.meta, limits, where, sides)
            # a stopped or e-stopped episode is kept as evidence, outside metrics and policy
            metrics = {} if partial else loop.record_episode(record)
            with self.context.session_factory() as db:
                store_episode(
                    db, self.session_id, *where, record, metrics, limits=limits, partial=partial
                )
                store_incidents(db, self.session_id, drafts)
            if partial:
                return
        self._progress(loop.iteration, 0)
        self._report(Status.COMPLETED, None)

    def _update(self, loop: TherapyLoop) -> None:
        """The policy update after an iteration; a rejected reference is a safety incident."""
        self.block.write_phase("update", loop.iteration, loop.episode)
        result = loop.finish_iteration()
        drafts = [] if not result.rejected else [reference_rejected(result.index, result.rejected)]
        with self.context.session_factory() as db:
            store_iteration(db, self.session_id, result)
            store_incidents(db, self.session_id, drafts)
        self._set_overlay(loop, result)

    def _order(
        self, loop: TherapyLoop, request: EpisodeRequest, sides: BrowserSides
    ) -> EpisodeOrder:
        return EpisodeOrder(
            request.iteration,
            request.episode,
            loop.plan.task,
            request.config,
            request.reference,
            self.pace == "realtime",
            sides.patient,
            sides.therapist,
        )

    def _prepare(self, loop: TherapyLoop, sides: BrowserSides) -> None:
        """Have the worker compute the start snapshot now, before the first episode."""
        request = loop.next_episode()
        if request is None:
            return
        self._ask(Prepare(self._order(loop, request, sides)), Prepared)
        self.worker_ready.set()

    def _hold_while_paused(self) -> None:
        while self.block.flag("pause") and not self.ending:
            self._wake.wait(0.1)
            self._wake.clear()

    # ------------------------------------------------------------ the worker
    def _start_worker(self) -> None:
        parent, child = SPAWN.Pipe()
        worker = SPAWN.Process(
            target=worker_main,
            args=(child, self.block),
            daemon=True,
            name=f"control-worker-{self.session_id}",
        )
        worker.start()
        self.worker = worker  # only a started process: _stop_worker may join it
        child.close()
        self.conn = parent
        first = self._receive()
        if not isinstance(first, Ready):
            raise WorkerDied(f"unexpected first message {first!r}")

    def _run_episode(self, order: EpisodeOrder) -> tuple[EpisodeRecord, bool, AppliedLimits]:
        """The episode's record, whether a stop or e-stop cut it short (partial), and the
        limits the worker enforced in it."""
        done = self._ask(RunEpisode(order), EpisodeDone)
        meta = done.meta
        self.last_overruns = meta.overruns
        partial = meta.estopped or meta.stopped
        return EpisodeRecord.from_arrays(done.arrays, meta), partial, done.limits

    def _ask(self, order: Order, expected: type[R]) -> R:
        """Send one order and wait for its answer (a worker-side error is raised here)."""
        self.conn.send(order)
        reply = self._receive()
        if isinstance(reply, WorkerFailed):
            raise WorkerError(reply.message)
        if not isinstance(reply, expected):
            raise WorkerDied(f"expected {expected.__name__}, got {reply!r}")
        return reply

    def _receive(self) -> Reply:
        while not self.conn.poll(POLL):
            if not self.worker.is_alive():
                raise WorkerDied(f"exit code {self.worker.exitcode}")
        try:
            reply: Reply = self.conn.recv()
            return reply
        except (EOFError, OSError) as exc:
            raise WorkerDied(str(exc)) from exc

    def _stop_worker(self) -> None:
        if self.worker is None:
            return
        with contextlib.suppress(OSError, AttributeError):
            self.conn.send(Quit())
        self.worker.join(2.0)
        if self.worker.is_alive():
            self.worker.terminate()
            self.worker.join(2.0)

    # ------------------------------------------------------------ reporting
    def _progress(self, iteration: int, episode: int) -> None:
        self.overruns_total += self.last_overruns
        self.last_overruns = 0
        with self.context.session_factory() as db:
            update_progress(
                db,
                self.session_id,
                iteration=iteration,
                episode=episode,
                overrun_count=self.overruns_total,
            )

    def _report(
        self, status: Status, reason: Reason | None, incident: IncidentDraft | None = None
    ) -> None:
        self.error = reason.message if reason is not None else None
        try:
            with self.context.session_factory() as db:
                if get_session(db, self.session_id).status in (Status.RUNNING, Status.PAUSED):
                    set_session_status(
                        db,
                        self.session_id,
                        status,
                        reason=self.error,
                        reason_code=reason.code if reason is not None else None,
                        incident=incident,
                    )
                    self.status = status.value
        except Exception:  # the session may have been stopped meanwhile
            log.exception("could not report %s for session %s", status, self.session_id)

    def _fault(self, reason: Reason, actor_role: str) -> None:
        """End the session as faulted with a stable reason and a fault incident."""
        frame = self.block.read(self.status)
        self._report(Status.FAULTED, reason, incidents.fault(reason, frame, actor_role))

    def _set_overlay(self, loop: TherapyLoop, result: IterationResult | None) -> None:
        spec = loop.spec
        step = max(1, len(spec.t) // 400)
        ref = loop.reference.position[::step]
        overlay = IterationOverlay(loop.iteration, spec.x_e[::step].copy(), ref.copy())
        if result is not None and result.update is not None:
            overlay = _with_update(overlay, result)
            self.via_points = tuple(
                LiveViaPoint(float(v.t), (float(v.x[0]), float(v.x[1])), v.source)
                for v in result.via_points
                if v.source in ("therapist", "skill")
            )
        self.overlay = overlay


def _with_update(overlay: IterationOverlay, result: IterationResult) -> IterationOverlay:
    """The overlay with the update's preference model, via-points and the therapist's
    corrections (what became of each push)."""
    u = result.update
    assert u is not None
    sd = np.sqrt(np.maximum(np.diagonal(u.sigma_w, axis1=1, axis2=2), 0.0))
    vias = [v for v in result.via_points if v.source in ("therapist", "skill")]
    governor = result.update_report()["governor"] or {}
    notes = tuple(
        CorrectionNote(c.episode, c.t, c.peak_force, c.share, c.shift, c.dropped)
        for c in result.corrections
    )
    return replace(
        overlay,
        gmr_mean=u.mu_w.copy(),
        gmr_sd=sd,
        via_points=np.array([v.x for v in vias]).reshape(-1, 2),
        corrections=notes,
        rejected=result.rejected_bound,
        limited_by=governor.get("limited_by"),
        limit=governor.get("limit") or float("nan"),
    )
