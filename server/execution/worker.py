"""The control worker process: owns one Testbed (MuJoCo pair) and runs episodes on command.

It is the only place that steps physics. Safety lives here: references are validated by
``Testbed.run_episode``; browser human forces are applied through
:class:`control.humans.ExternalInput` (TTL 250 ms, clamp 30 N); e-stop and stop flags are
checked every 10 ms. Messages on the pipe (tuples, first item the kind):

  web -> worker: ("prepare", EpisodeOrder) | ("episode", EpisodeOrder) | ("quit",)
  worker -> web: ("ready", n_bodies) | ("record", iteration, episode, arrays, meta)
                 | ("prepared",) | ("error", message)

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
from control.record import PlanarTrajectory
from control.tasks import DesiredMotion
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


def worker_main(conn: Connection, block: SharedBlock) -> None:
    """Process entry point: serve episode orders until "quit" or the pipe closes."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    from control.episode import Testbed
    from control.geometry import scene_geometry

    bed = Testbed()
    body_ids = scene_geometry(bed.model).body_ids
    conn.send(("ready", len(body_ids)))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message[0] not in ("episode", "prepare"):
            return
        try:
            if message[0] == "prepare":
                bed.prepare(message[1].task, message[1].config)
                conn.send(("prepared",))
                continue
            with _priority(message[1].realtime):
                conn.send(_run(bed, message[1], block, body_ids))
        except Exception as exc:  # report, keep serving: the driver decides
            conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"))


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
) -> tuple[Any, ...]:
    from control.episode import LiveLink
    from control.humans import ExternalInput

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
    meta = {**record.meta, **applied_limits(order.config)}
    return ("record", order.iteration, order.episode, record.arrays(), meta)


def applied_limits(config: EpisodeConfig) -> dict[str, float | list[float]]:
    """The limits and gains this worker enforced in an episode, stored with its record: the
    evidence that a session's parameters reached the worker, and the thresholds of its
    safety-limit incidents (``server.execution.incidents``)."""
    return {
        "limit_corrective_force": config.safety.corrective_force_max,  # [N] per planar axis
        "limit_input_ttl": config.safety.human_input_ttl,  # [s]
        "limit_human_force": config.safety.human_force_max,  # [N] browser-force clamp
        "patient_stiffness_xy": [float(k) for k in config.patient_gains.stiffness[:2]],  # [N/m]
        "patient_damping_xy": [float(d) for d in config.patient_gains.damping[:2]],  # [N s/m]
    }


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

    def __call__(self, k: int, bed: Any) -> str | None:
        self._publish(k, bed)
        if self.block.flag("estop"):
            return "estop"
        if self.block.flag("stop"):
            return "stop"
        if self.block.flag("pause"):
            return self._hold()
        return None

    def _hold(self) -> str | None:
        """Paused: freeze physics until resumed (or stopped); then re-anchor the pacer."""
        self.block.write_phase("paused", self.order.iteration, self.order.episode)
        while self.block.flag("pause"):
            if self.block.flag("estop"):
                return "estop"
            if self.block.flag("stop"):
                return "stop"
            time.sleep(0.01)
        return "resync"

    def _publish(self, k: int, bed: Any) -> None:
        d, s, slots = bed.data, self.block.begin_write(), self.slots
        pa, ta = bed.arms["patient"], bed.arms["therapist"]
        n = min(k, len(self.x_e) - 1)
        s[slots["time"]] = k * bed.dt
        s[slots["iteration"]] = self.order.iteration
        s[slots["episode"]] = self.order.episode
        s[slots["phase"]] = PHASES.index("episode")
        s[slots["x_e"]] = self.x_e[n]
        s[slots["x_r"]] = self.x_r[n]
        s[slots["patient"]] = d.site_xpos[pa.handle_site] - pa.base
        s[slots["therapist"]] = d.site_xpos[ta.handle_site] - ta.base
        s[slots["corrective_force"]] = d.actuator_force[pa.impedance.start : pa.impedance.start + 2]
        forces = bed.last_forces
        s[slots["patient_force"]] = forces[0:2]
        s[slots["therapist_force"]] = forces[4:6]
        residual = bed.observer.catch_up(k)  # deferred observer: fold in the last steps
        s[slots["f_ext_therapist"]] = bed.jac.pinv_jt[1, :2] @ residual[ta.dof]
        s[slots["overruns"]] = bed.status.get("overruns", 0)
        s[slots["wall_time"]] = time.monotonic()
        self.block.poses[:, :3] = d.xpos[self.ids]
        self.block.poses[:, 3:] = d.xquat[self.ids]
        self.block.end_write()
