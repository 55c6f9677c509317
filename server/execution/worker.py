"""The control worker process: owns one Testbed (MuJoCo pair) and runs episodes on command.

It is the only place that steps physics. Safety lives here: references are validated by
``Testbed.run_episode``; browser human forces are applied through
:class:`control.humans.ExternalInput` (TTL 250 ms, clamp 30 N); e-stop and stop flags are
checked every 20 ms. Messages on the pipe (frozen dataclasses, pickled):

  web -> worker: Prepare(order) | RunEpisode(order) | Quit()
  worker -> web: Ready(n_bodies) first, then one answer per order:
                 Prepared() | EpisodeDone(iteration, episode, arrays, meta) | WorkerFailed(message)
  (meta: control.record.EpisodeMeta)

Real-time episodes run at a raised scheduling priority (nice -10) when the process may
raise it (root / CAP_SYS_NICE), so the 1 kHz loops win over the web process's bursts
(record persistence, policy updates); fast episodes keep the normal priority.
"""

from __future__ import annotations

import contextlib
import os
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from control.config import EpisodeConfig
from control.live import LiveCommand, LiveView
from control.record import EpisodeMeta, PlanarTrajectory
from control.tasks import DesiredMotion
from control.types import FloatArray
from server.execution.shared import PHASES, SharedBlock, offsets

PUBLISH_EVERY = 20  # steps between state samples and flag checks (50 Hz)


@dataclass(frozen=True)
class EpisodeOrder:
    """One episode for the worker to run."""

    iteration: int
    episode: int
    task: DesiredMotion
    config: EpisodeConfig
    reference: PlanarTrajectory
    realtime: bool
    patient_browser: bool
    therapist_browser: bool


@dataclass(frozen=True)
class Prepare:
    """Compute the start snapshot of ``order``'s task now (before the first episode)."""

    order: EpisodeOrder


@dataclass(frozen=True)
class RunEpisode:
    """Run one episode and answer with its record."""

    order: EpisodeOrder


@dataclass(frozen=True)
class Quit:
    """Leave the serving loop; the process exits."""


Order = Prepare | RunEpisode | Quit


@dataclass(frozen=True)
class Ready:
    """The worker has loaded its test bed (the scene has ``n_bodies`` visual bodies)."""

    n_bodies: int


@dataclass(frozen=True)
class Prepared:
    """The start snapshot of a :class:`Prepare` order is ready."""


@dataclass(frozen=True)
class EpisodeDone:
    """A finished (or stopped) episode: its 1 kHz arrays and the record's metadata."""

    iteration: int
    episode: int
    arrays: dict[str, FloatArray]
    meta: EpisodeMeta
    limits: AppliedLimits


@dataclass(frozen=True)
class AppliedLimits:
    """The limits and gains a worker enforced in an episode, stored with its record: the
    evidence that a session's parameters reached the worker, and the thresholds of its
    safety-limit incidents (``server.execution.incidents``)."""

    corrective_force: float  # [N] per planar axis
    input_ttl: float  # [s] a browser force older than this is dropped
    human_force: float  # [N] browser-force clamp
    patient_stiffness_xy: tuple[float, float]  # [N/m]
    patient_damping_xy: tuple[float, float]  # [N s/m]

    @classmethod
    def of(cls, config: EpisodeConfig) -> AppliedLimits:
        """What a worker running ``config`` enforces."""
        k, d = config.patient_gains.stiffness, config.patient_gains.damping
        return cls(
            config.safety.corrective_force_max,
            config.safety.human_input_ttl,
            config.safety.human_force_max,
            (float(k[0]), float(k[1])),
            (float(d[0]), float(d[1])),
        )

    def to_json(self) -> dict[str, float | list[float]]:
        """The keys stored in the episode's meta (``limit_*`` and the planar gains)."""
        return {
            "limit_corrective_force": self.corrective_force,
            "limit_input_ttl": self.input_ttl,
            "limit_human_force": self.human_force,
            "patient_stiffness_xy": list(self.patient_stiffness_xy),
            "patient_damping_xy": list(self.patient_damping_xy),
        }


@dataclass(frozen=True)
class WorkerFailed:
    """An order raised; the worker keeps serving and the driver decides."""

    message: str


Reply = Ready | Prepared | EpisodeDone | WorkerFailed


def worker_main(conn: Connection, block: SharedBlock) -> None:
    """Process entry point: serve orders until :class:`Quit` or the pipe closes."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    from control.episode import Testbed
    from control.scene import scene_geometry

    bed = Testbed()
    body_ids = scene_geometry(bed.model).body_ids
    conn.send(Ready(len(body_ids)))
    while True:
        try:
            order: Order = conn.recv()
        except (EOFError, OSError):
            return
        if isinstance(order, Quit):
            return
        try:
            conn.send(_serve(bed, order, block, body_ids))
        except Exception as exc:  # report, keep serving: the driver decides
            conn.send(WorkerFailed(f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"))


def _serve(
    bed: Any, order: Prepare | RunEpisode, block: SharedBlock, body_ids: tuple[int, ...]
) -> Reply:
    if isinstance(order, Prepare):
        bed.prepare(order.order.task, order.order.config)
        return Prepared()
    with _priority(order.order.realtime):
        return _run(bed, order.order, block, body_ids)


@contextlib.contextmanager
def _priority(raise_it: bool, nice: int = -10) -> Iterator[None]:
    """Run at ``nice`` while ``raise_it`` (silently keeps the priority if not permitted)."""
    before = os.getpriority(os.PRIO_PROCESS, 0)
    raised = False
    if raise_it:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
            raised = True
        except OSError:
            pass
    try:
        yield
    finally:
        if raised:
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, 0, before)


def _run(
    bed: Any, order: EpisodeOrder, block: SharedBlock, body_ids: tuple[int, ...]
) -> EpisodeDone:
    from control.humans import ExternalInput
    from control.live import LiveLink

    safety = order.config.safety

    def source(buffer: Any, wanted: bool) -> ExternalInput | None:
        ttl, cap = safety.human_input_ttl, safety.human_force_max
        return ExternalInput(buffer, ttl, cap) if wanted else None

    publisher = _Publisher(block, order, body_ids)
    live = LiveLink(
        callback=publisher,
        every=PUBLISH_EVERY,
        patient_input=source(block.patient_input, order.patient_browser),
        therapist_input=source(block.therapist_input, order.therapist_browser),
    )
    record = bed.run_episode(
        order.task, order.config, order.reference, realtime=order.realtime, live=live
    )
    block.write_phase("idle", order.iteration, order.episode)
    limits = AppliedLimits.of(order.config)
    return EpisodeDone(order.iteration, order.episode, record.arrays(), record.meta, limits)


class _Publisher:
    """LiveLink callback: writes the state sample and obeys the command flags."""

    def __init__(self, block: SharedBlock, order: EpisodeOrder, body_ids: tuple[int, ...]) -> None:
        self.block = block
        self.order = order
        self.ids = np.asarray(body_ids)
        self.slots = offsets()
        t = order.task.time_grid(0.001)
        self.x_e = order.task.sample(t)[0]
        self.x_r = order.reference.position

    def __call__(self, k: int, view: LiveView) -> LiveCommand | None:
        self._publish(k, view)
        if self.block.flag("estop"):
            return "estop"
        if self.block.flag("stop"):
            return "stop"
        if self.block.flag("pause"):
            return self._hold()
        return None

    def _hold(self) -> LiveCommand | None:
        """Paused: freeze physics until resumed (or stopped); then re-anchor the pacer."""
        self.block.write_phase("paused", self.order.iteration, self.order.episode)
        while self.block.flag("pause"):
            if self.block.flag("estop"):
                return "estop"
            if self.block.flag("stop"):
                return "stop"
            time.sleep(0.01)
        return "resync"

    def _publish(self, k: int, view: LiveView) -> None:
        d, s, slots = view.data, self.block.begin_write(), self.slots
        pa, ta = view.patient, view.therapist
        n = min(k, len(self.x_e) - 1)
        s[slots["time"]] = k * view.dt
        s[slots["iteration"]] = self.order.iteration
        s[slots["episode"]] = self.order.episode
        s[slots["phase"]] = PHASES.index("episode")
        s[slots["x_e"]] = self.x_e[n]
        s[slots["x_r"]] = self.x_r[n]
        s[slots["patient"]] = d.site_xpos[pa.handle_site] - pa.base
        s[slots["therapist"]] = d.site_xpos[ta.handle_site] - ta.base
        s[slots["corrective_force"]] = d.actuator_force[pa.impedance.start : pa.impedance.start + 2]
        s[slots["patient_force"]] = view.forces[0:2]
        s[slots["therapist_force"]] = view.forces[4:6]
        s[slots["f_ext_therapist"]] = view.therapist_force_estimate(k)
        s[slots["overruns"]] = view.status.overruns
        s[slots["wall_time"]] = time.monotonic()
        self.block.poses[:, :3] = d.xpos[self.ids]
        self.block.poses[:, 3:] = d.xquat[self.ids]
        self.block.end_write()
