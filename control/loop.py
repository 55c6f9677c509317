"""The hot 1 kHz loop: one run of a plan on the rig, advanced in batches by its caller.

Each control step is ``observer -> patient set-point -> mj_step1 -> controllers, humans,
schedules -> record -> mj_step2``: the controllers see the state of this step, not of the
previous one. :class:`EpisodeStepper` sets a run up (gains, observer, torque-rate limiter,
recorder, schedules, cached MjData views) and :meth:`EpisodeStepper.advance` runs up to
``batch`` steps and returns. The per-step body lives inline in one generator
(:func:`_step_bodies`) whose locals are bound once per batch, so a step is a handful of in-place
numpy operations on cached views plus scalar float arithmetic; nothing is allocated per step
except Python floats. Live callbacks, stop and e-stop are handled between batches (a batch
ends right after every callback step).

Pacing is the caller's: :func:`run_loop` (one episode) sleeps by deadline every PACE_BATCH
steps in real-time runs (:func:`pace`) and runs all steps in one batch otherwise; a scheduler
stepping many episodes in lockstep calls ``advance`` on each and paces the round itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Generator
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import mujoco
import numpy as np

from control.config import EpisodeConfig, PatientConfig
from control.errors import UnstableSimulation
from control.humans import ExternalInput, spasticity
from control.live import LiveCommand, LiveLink, LiveView, LoopStatus
from control.observer import JacobianCache, MomentumObserver
from control.pacing import DeadlinePacer
from control.plan import ESTOP_GAINS, EpisodePlan, patient_gains
from control.record import EpisodeMeta, EpisodeRecord
from control.recorder import NoRecording, Recorder
from control.rig import Rig
from control.scene import set_impedance_gains
from control.schedules import ForceTransmission, VariableStiffness
from control.stepping import TorqueRateLimiter, count_rate_violations
from control.tasks import DesiredMotion
from control.types import HOME_Q, FloatArray

PACE_BATCH = 20  # real-time runs sleep every 20 steps (20 ms bursts), never behind the clock
ESTOP_HOLD = 0.5  # damping-only hold after an e-stop before the episode ends [s]
Store = Callable[[int, float, float, float, float, float, float, float], None]
TherapistForce = Callable[[int, float, float], tuple[float, float]]


@dataclass(frozen=True)
class LoopOutcome:
    """What one run of the loop produced: the record, the steps, the final observer residual
    and the counters (in ``meta``; also the record's meta)."""

    record: EpisodeRecord | None  # None for an unrecorded run (the approach)
    steps: int  # steps simulated [steps]
    residual: FloatArray  # observer residual r after the last step, (nv,) [Nm]
    meta: EpisodeMeta  # what ran and the loop's counters (overruns, interventions, ...)
    status: LoopStatus  # the final status (phase "idle")


def run_loop(stepper: EpisodeStepper) -> LoopOutcome:
    """Run ``stepper`` to its end and finish it: a real-time run sleeps by deadline every
    PACE_BATCH steps, a fast one runs all its steps in one batch."""
    if not stepper.realtime:
        stepper.advance(stepper.end)
        return stepper.finish(None)
    pacer = DeadlinePacer(stepper.dt)
    pace(stepper, pacer, PACE_BATCH)
    return stepper.finish(pacer)


def pace(stepper: EpisodeStepper, pacer: DeadlinePacer, batch: int) -> None:
    """Advance ``stepper`` to its end in batches of ``batch`` steps, each ended by deadline."""
    pacer.start()
    while not stepper.done:
        before = stepper.steps
        stepper.advance(batch)
        if stepper.status.resync:
            stepper.status.resync = False
            pacer.start()
        else:
            pacer.wait(stepper.steps - before)
        stepper.status.overruns = pacer.overruns


class _Machinery(NamedTuple):
    model: mujoco.MjModel
    data: mujoco.MjData
    observe: Callable[[int], None]  # MomentumObserver.update (before mj_step1)
    step1: Callable[[mujoco.MjModel, mujoco.MjData], None]
    step2: Callable[[], None]  # mj_step2, torque-rate limited when the limiter is active
    posture: Callable[[], None]  # refresh the Jacobians and the null-space torque tau_ns
    refresh: int  # posture refresh period [steps]
    store: Store  # Recorder.store


class _Rows(NamedTuple):
    target: FloatArray  # (n, 3) patient set-point, world [m]
    feedforward: FloatArray  # (n, 6) patient impedance ctrl [N]
    drive: list[list[float]]  # (n, 2) patient K_h x_pref + D_h v_pref [N]
    noise: list[list[float]]  # (n, 2) patient noise [N]
    xd_e: list[list[float]]  # (n, 2) desired velocity for baseline 1, else empty [m/s]
    busy: list[bool] | None  # steps in which the simulated therapist may act
    therapist_force: TherapistForce  # SimulatedTherapist.force


class _PatientSide(NamedTuple):
    mocap: FloatArray  # (3,) set-point x_d, world [m]
    ctrl: FloatArray  # (6,) impedance ctrl [N, Nm]
    handle: FloatArray  # (3,) handle position, world [m]
    handle_quat: FloatArray  # (4,) handle orientation, world
    velocity: FloatArray  # (6,) handle twist relative to the set-point [m/s, rad/s]
    error: FloatArray  # (6,) handle pose relative to the set-point [m, rad]
    wrench: FloatArray  # (6,) xfrc_applied of the handle body [N, Nm]
    b1_bias: FloatArray  # (2, 10) biasprm of the x, y impedance actuators
    base_x: float  # [m], world
    base_y: float


class _TherapistSide(NamedTuple):
    mocap: FloatArray  # (3,) set-point = patient handle + base offset, world [m]
    mocap_quat: FloatArray  # (4,) = the patient handle's orientation
    ctrl: FloatArray  # (6,) impedance ctrl = D_Th * patient twist [N, Nm]
    damping: FloatArray  # (6,) D_Th
    offset: FloatArray  # (3,) therapist base - patient base [m]
    handle: FloatArray  # (3,) handle position, world [m]
    wrench: FloatArray  # (6,) xfrc_applied of the handle body [N, Nm]
    base_x: float  # [m], world
    base_y: float


class _Joints(NamedTuple):
    motors: FloatArray  # (14,) joint motor ctrl [Nm]
    bias: FloatArray  # (nv,) qfrc_bias (gravity and Coriolis) [Nm]
    posture: FloatArray  # (nv,) null-space posture torque tau_ns [Nm]
    pinv_therapist: FloatArray  # (2, 7) planar rows of pinv(J_Th^T)
    residual_therapist: FloatArray  # (7,) the therapist arm's observer residual [Nm]


class _Humans(NamedTuple):
    K_h: float  # [N/m]
    D_h: float  # [N s/m]
    F_h: float  # intent saturation [N]
    spastic: bool
    patient: PatientConfig  # for control.humans.spasticity
    anchor_x: float  # band anchor, base frame [m]
    anchor_y: float
    rest_length: float  # L0 [m]
    force_100: float  # [N] at 100 % elongation
    force_200: float  # [N] at 200 % elongation


class _Sources(NamedTuple):
    stiffness: VariableStiffness | None  # baseline 1
    transmission: ForceTransmission | None  # baseline 2
    patient_input: ExternalInput | None  # browser patient (replaces the simulated one)
    therapist_input: ExternalInput | None  # browser therapist (adds to the simulated one)


def _step_bodies(loop: _Loop) -> Generator[int, int, None]:
    """The per-step body, inline: ``send(stop)`` runs the steps up to ``stop``, yields it."""
    done, stiffness_xy = 0, loop.stiffness_xy
    while True:
        stop = yield done
        m, d, observe, step1, step2, posture, refresh, store = loop.machinery
        target, feedforward, drive, noise, xd_e, busy, therapist_force = loop.rows
        mocap_p, ctrl_p, handle_p, quat_p, vel_p, err_p, wrench_p, b1_bias, bx, by = loop.patient
        mocap_t, quat_t, ctrl_t, damp_t, offset, handle_t, wrench_t, tbx, tby = loop.therapist
        motors, bias, tau_ns, pinv_t, r_t = loop.joints
        K_h, D_h, F_h, spastic, patient, ax, ay, l0, f100, f200 = loop.humans
        b1, b2, patient_input, therapist_input = loop.sources
        for k in range(done, stop):
            observe(k)
            mocap_p[:] = target[k]
            step1(m, d)
            np.add(handle_p, offset, out=mocap_t)  # therapist arm: the patient pose and twist
            quat_t[:] = quat_p
            np.multiply(damp_t, vel_p, out=ctrl_t)
            if k % refresh == 0:
                posture()
            np.add(bias, tau_ns, out=motors)  # gravity/Coriolis and the null-space posture
            ctrl_p[:] = feedforward[k]
            x, y, _ = handle_p.tolist()
            x, y, vx, vy = x - bx, y - by, float(vel_p[0]), float(vel_p[1])
            if b1 is not None:  # baseline 1: K and D from the filtered error norm
                stiffness_xy, damping = b1.step(math.hypot(float(err_p[0]), float(err_p[1])))
                b1_bias[:, 1], b1_bias[:, 2] = -stiffness_xy, -damping
                ctrl_p[0], ctrl_p[1] = damping * xd_e[k][0], damping * xd_e[k][1]
            if patient_input is not None:
                fx, fy, _ = patient_input.read()
            else:  # sat_F_h(K_h (x_pref - x) + D_h (v_pref - v)) + noise + spasticity
                fx, fy = drive[k][0] - K_h * x - D_h * vx, drive[k][1] - K_h * y - D_h * vy
                norm = math.hypot(fx, fy)
                if norm > F_h:
                    fx, fy = fx * F_h / norm, fy * F_h / norm
                fx, fy = fx + noise[k][0], fy + noise[k][1]
                if spastic:
                    sx, sy = spasticity(vx, vy, patient)
                    fx, fy = fx + sx, fy + sy
            dx, dy = ax - x, ay - y  # the band: tension only, piecewise linear (band_force)
            length = math.hypot(dx, dy)
            elong = (length - l0) / l0
            gx = gy = 0.0
            if elong > 0.0:
                mag = f100 * elong if elong <= 1.0 else f100 + (f200 - f100) * (elong - 1.0)
                gx, gy = mag * dx / length, mag * dy / length
            wrench_p[0], wrench_p[1] = fx + gx, fy + gy
            tx = ty = 0.0
            if busy is not None and busy[k]:
                hx, hy, _ = handle_t.tolist()
                tx, ty = therapist_force(k, hx - tbx, hy - tby)
            if therapist_input is not None:
                tx, ty = therapist_input.add_to(tx, ty)
            wrench_t[0], wrench_t[1] = tx, ty
            if b2 is not None:  # baseline 2: the therapist's estimated force, transmitted
                ctrl_p[0], ctrl_p[1] = b2.step(*(pinv_t @ r_t).tolist())
            store(k, fx, fy, gx, gy, tx, ty, stiffness_xy)
            step2()
        done = stop


class _Loop:
    """Everything one run needs, resolved once; :meth:`estop` swaps what the hold changes."""

    def __init__(
        self,
        rig: Rig,
        plan: EpisodePlan,
        cfg: EpisodeConfig,
        start_residual: FloatArray,
        *,
        record: bool,
        realtime: bool,
        live: LiveLink,
        rng: np.random.Generator | None,
    ) -> None:
        gains = patient_gains(cfg)
        set_impedance_gains(rig.model, rig.patient, gains, cfg.safety.corrective_force_max)
        set_impedance_gains(rig.model, rig.therapist, cfg.therapist_gains)
        self.rig, self.plan, self.cfg = rig, plan, cfg
        self.observer = _observer(rig, plan, cfg, record, live, rng)
        self.observer.start(start_residual)
        self.limiter = _limiter(rig, cfg, realtime)
        self.recorder = _recorder(rig, plan, cfg, self.observer, self.limiter) if record else None
        self.stiffness_xy = gains.stiffness[0]  # planar K in use (baseline 1 varies it) [N/m]
        b1 = VariableStiffness(cfg.baseline1, rig.dt) if cfg.method == "baseline1" else None
        b2 = ForceTransmission(cfg.baseline2, rig.dt) if cfg.method == "baseline2" else None
        self.transmission = b2
        self.forces = np.zeros(6)  # the live view's copy of the step's human forces [N]
        tau_ns = np.zeros(rig.model.nv)
        self.machinery = self._machinery(tau_ns)
        self.rows = _rows(plan, b1 is not None)
        self.patient = _patient_side(rig)
        self.therapist = _therapist_side(rig, cfg)
        self.joints = _joints(rig, self.observer, tau_ns)
        self.humans = _humans(cfg)
        self.sources = _Sources(b1, b2, live.patient_input, live.therapist_input)

    def _machinery(self, tau_ns: FloatArray) -> _Machinery:
        rig, cfg, limiter = self.rig, self.cfg, self.limiter
        m, d = rig.model, rig.data
        k_n = cfg.controller.nullspace_stiffness
        q_home = np.tile(np.array(HOME_Q), 2)
        posture = partial(_nullspace, rig.jacobians, d, q_home, k_n, 2.0 * math.sqrt(k_n), tau_ns)
        step2 = limiter.step2 if limiter.active else partial(mujoco.mj_step2, m, d)
        store = self.recorder.store if self.recorder is not None else NoRecording().store
        refresh, observe = cfg.controller.nullspace_refresh, self.observer.update
        return _Machinery(m, d, observe, mujoco.mj_step1, step2, posture, refresh, store)

    def view(self, status: LoopStatus) -> LiveView:
        """What the live callback reads (``forces`` is refreshed before each call)."""
        rig = self.rig
        return LiveView(
            rig.data,
            rig.patient,
            rig.therapist,
            rig.dt,
            self.forces,
            status,
            self.observer,
            rig.jacobians,
        )

    def publish_forces(self, k: int) -> None:
        """Copy step ``k``'s human forces for the live view."""
        if self.recorder is not None:
            self.forces[:] = self.recorder.humans[k]

    def estop(self, k: int) -> None:
        """From step k + 1 on: damping-only gains on both arms, the set-point frozen, no
        feed-forward, no schedules, no simulated therapist and the patient released."""
        rig, rows = self.rig, self.rows
        for arm in (rig.patient, rig.therapist):
            set_impedance_gains(rig.model, arm, ESTOP_GAINS, self.cfg.safety.corrective_force_max)
        held = np.broadcast_to(rows.target[k], rows.target.shape)
        still = np.broadcast_to(np.zeros(6), rows.feedforward.shape)
        self.rows = rows._replace(target=held, feedforward=still, busy=None)
        released = ExternalInput()  # never set: reads zero force
        self.sources = _Sources(None, None, released, self.sources.therapist_input)

    def counters(self, steps: int) -> tuple[int, int, int]:
        """(torque-rate limited steps, therapist interventions, baseline-2 transmissions)."""
        limiter, recorder = self.limiter, self.recorder
        limited = limiter.engaged
        if not limiter.active and recorder is not None:
            limited = count_rate_violations(recorder.applied_torques(steps), limiter.max_delta)
        therapist, b2 = self.plan.therapist, self.transmission
        interventions = therapist.interventions if therapist is not None else 0
        return limited, interventions, b2.openings if b2 is not None else 0

    def final_residual(self, steps: int) -> FloatArray:
        """The observer residual r after the last step (call after the record is closed)."""
        if self.observer.deferred and self.recorder is not None:
            return self.recorder.final_residual(steps)
        return self.observer.r.copy()


def _observer(
    rig: Rig,
    plan: EpisodePlan,
    cfg: EpisodeConfig,
    record: bool,
    live: LiveLink,
    rng: np.random.Generator | None,
) -> MomentumObserver:
    """Deferred (evaluated after the run) unless something reads the estimate in the loop:
    baseline 2 transmits it, a live observer is asked for, or the run is not recorded."""
    n, nv = plan.n_steps, rig.model.nv
    noise = None
    if cfg.observer.torque_noise != 0.0 and rng is not None:
        noise = rng.standard_normal((n, nv)) * cfg.observer.torque_noise
    live_estimate = cfg.method == "baseline2" or live.live_observer
    deferred = n if (record and not live_estimate) else 0
    return MomentumObserver(rig.model, rig.data, cfg.observer, noise, deferred_steps=deferred)


def _limiter(rig: Rig, cfg: EpisodeConfig, realtime: bool) -> TorqueRateLimiter:
    """Active in real-time runs (or when asked); else monitored: verified afterwards."""
    mode = cfg.controller.rate_limit_mode
    active = mode == "active" or (mode == "auto" and realtime)
    return TorqueRateLimiter(rig.model, rig.data, cfg.controller.torque_rate_limit, active)


def _recorder(
    rig: Rig,
    plan: EpisodePlan,
    cfg: EpisodeConfig,
    observer: MomentumObserver,
    limiter: TorqueRateLimiter,
) -> Recorder:
    """A monitored limiter needs the applied torques; a deferred observer logs them anyway."""
    track_torque = not limiter.active and not observer.deferred
    return Recorder(rig, plan, observer, cfg.controller.nullspace_refresh, track_torque)


def _rows(plan: EpisodePlan, baseline1: bool) -> _Rows:
    therapist = plan.therapist
    busy = therapist.busy if therapist is not None else None
    force = therapist.force if therapist is not None else _no_therapist
    xd_e = plan.xd_e.tolist() if baseline1 else []
    return _Rows(plan.target, plan.feedforward, plan.drive, plan.noise, xd_e, busy, force)


def _no_therapist(k: int, x: float, y: float) -> tuple[float, float]:
    """Never called: without a simulated therapist no step is busy."""
    return 0.0, 0.0


def _patient_side(rig: Rig) -> _PatientSide:
    d, arm = rig.data, rig.patient
    b1_bias = rig.model.actuator_biasprm[arm.impedance.start : arm.impedance.start + 2]
    return _PatientSide(
        d.mocap_pos[arm.mocap],
        d.ctrl[arm.impedance],
        d.site_xpos[arm.handle_site],
        d.xquat[arm.handle_body],
        d.actuator_velocity[arm.impedance],
        d.actuator_length[arm.impedance],
        d.xfrc_applied[arm.handle_body],
        b1_bias,
        float(arm.base[0]),
        float(arm.base[1]),
    )


def _therapist_side(rig: Rig, cfg: EpisodeConfig) -> _TherapistSide:
    d, arm, patient = rig.data, rig.therapist, rig.patient
    return _TherapistSide(
        d.mocap_pos[arm.mocap],
        d.mocap_quat[arm.mocap],
        d.ctrl[arm.impedance],
        np.asarray(cfg.therapist_gains.damping),
        arm.base - patient.base,
        d.site_xpos[arm.handle_site],
        d.xfrc_applied[arm.handle_body],
        float(arm.base[0]),
        float(arm.base[1]),
    )


def _joints(rig: Rig, observer: MomentumObserver, tau_ns: FloatArray) -> _Joints:
    d = rig.data
    motors = d.ctrl[rig.patient.motors.start : rig.therapist.motors.stop]
    pinv_therapist = rig.jacobians.pinv_jt[1, :2]
    return _Joints(motors, d.qfrc_bias, tau_ns, pinv_therapist, observer.r[rig.therapist.dof])


def _humans(cfg: EpisodeConfig) -> _Humans:
    patient, band = cfg.patient, cfg.band_config
    return _Humans(
        patient.stiffness,
        patient.damping,
        patient.max_force,
        patient.spasticity_gain > 0.0,
        patient,
        band.anchor[0],
        band.anchor[1],
        band.rest_length,
        band.force_100,
        band.force_200,
    )


def _nullspace(
    jacobians: JacobianCache,
    data: mujoco.MjData,
    q_home: FloatArray,
    k_n: float,  # [Nm/rad]
    d_n: float,  # 2 sqrt(k_n) [Nm s/rad]
    out: FloatArray,
) -> None:
    """Null-space posture torque of both arms: N (k_n (q_home - q) - 2 sqrt(k_n) q')."""
    jacobians.refresh()
    posture = (k_n * (q_home - data.qpos[:14]) - d_n * data.qvel[:14]).reshape(2, 7, 1)
    out[:14] = (jacobians.nullspace @ posture).reshape(14)


def _hold_steps(dt: float) -> int:
    """Steps j of the e-stop hold: the first with j * dt >= ESTOP_HOLD."""
    j = 0
    while j * dt < ESTOP_HOLD:
        j += 1
    return j


class EpisodeStepper:
    """One run of the loop, advanced by its caller up to ``batch`` steps at a time.

    ``advance`` returns after the batch, or earlier when the run ends (its planned steps, a
    stop, or the end of an e-stop hold); ``done`` says it ended; ``finish`` checks the state
    and returns the :class:`LoopOutcome`. ``status`` is shared with the live view.
    """

    def __init__(
        self,
        rig: Rig,
        plan: EpisodePlan,
        cfg: EpisodeConfig,
        task: DesiredMotion,
        start_residual: FloatArray,
        *,
        record: bool,
        realtime: bool = False,
        live: LiveLink | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        live = live or LiveLink()
        self._loop = _Loop(
            rig, plan, cfg, start_residual, record=record, realtime=realtime, live=live, rng=rng
        )
        self.task, self.realtime, self.dt = task, realtime, rig.dt
        self.status = LoopStatus("episode" if record else "approach", 0, plan.n_steps)
        self.steps, self.end = 0, plan.n_steps  # steps done, steps the run will have
        self.estopped = self.stopped = False
        self._callback, self._every = live.callback, max(1, live.every)
        self._view = self._loop.view(self.status)
        self._bodies = _step_bodies(self._loop)
        next(self._bodies)
        self.started = time.monotonic()

    @property
    def done(self) -> bool:
        """The run has ended (all planned steps, a stop, or the end of the e-stop hold)."""
        return self.steps >= self.end

    def advance(self, batch: int) -> int:
        """Run up to ``batch`` more steps; returns the number of steps done so far."""
        stop = min(self.steps + batch, self.end)
        while self.steps < stop:
            callback_step = self._next_callback_step()
            self.steps = self._bodies.send(min(stop, callback_step + 1))
            if self.steps == callback_step + 1:
                self._call_back(callback_step)
                stop = min(stop, self.end)
        return self.steps

    def _next_callback_step(self) -> int:
        if self._callback is None:
            return self.end
        return -(-self.steps // self._every) * self._every

    def _call_back(self, k: int) -> None:
        assert self._callback is not None
        self.status.step = k
        self._loop.publish_forces(k)
        self._obey(self._callback(k, self._view), k)

    def _obey(self, command: LiveCommand | None, k: int) -> None:
        if command == "stop":
            self.stopped = True
            self.end = k + 1
        elif command == "estop" and not self.estopped:
            self.estopped = True
            self._loop.estop(k)
            self.end = min(self.end, k + _hold_steps(self._loop.rig.dt) + 1)
        elif command == "resync":
            self.status.resync = True

    def finish(self, pacer: DeadlinePacer | None) -> LoopOutcome:
        """End the run (``pacer``: the real-time run's, for its counters) and assemble it;
        UnstableSimulation if the state is not finite."""
        self._bodies.close()
        ended, loop, steps = time.monotonic(), self._loop, self.steps
        self.status.phase, self.status.step = "idle", steps
        if not np.all(np.isfinite(loop.rig.data.qpos)):
            raise UnstableSimulation(f"non-finite joint state after {steps} steps")
        if loop.recorder is not None:
            loop.recorder.close(steps)
        meta = self._meta(pacer, ended)
        record = loop.recorder.finish(steps, meta) if loop.recorder is not None else None
        return LoopOutcome(record, steps, loop.final_residual(steps), meta, self.status)

    def _meta(self, pacer: DeadlinePacer | None, ended: float) -> EpisodeMeta:
        cfg, task = self._loop.cfg, self.task
        limited, interventions, transmissions = self._loop.counters(self.steps)
        return EpisodeMeta(
            method=cfg.method,
            stage=cfg.stage,
            seed=cfg.seed,
            task=task.name,
            duration=task.duration,
            corners=_pairs(task.corners),
            key_points=_pairs(task.key_points),
            key_times=tuple(task.key_times.tolist()),
            realtime=self.realtime,
            overruns=pacer.overruns if pacer is not None else 0,
            max_lag=pacer.max_lag if pacer is not None else 0.0,
            overrun_histogram_s=pacer.overruns_per_second(11) if pacer is not None else (),
            torque_rate_limit_active=self._loop.limiter.active,
            torque_rate_limited_steps=limited,
            interventions=interventions,
            transmissions=transmissions,
            estopped=self.estopped,
            stopped=self.stopped,
            started_monotonic=self.started,
            ended_monotonic=ended,
        )


def _pairs(points: FloatArray) -> tuple[tuple[float, float], ...]:
    return tuple((float(x), float(y)) for x, y in points.tolist())
