"""The hot 1 kHz loop of :class:`control.episode.Testbed` (kept lean on purpose).

Every name used per step is bound to a local before the loop; per-step work is a handful of
in-place numpy operations on cached MjData views plus scalar float arithmetic for the humans
and the schedules. Nothing is allocated per step except Python floats.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from control.config import EpisodeConfig
from control.humans import spasticity
from control.observer import MomentumObserver
from control.pacing import DeadlinePacer
from control.record import EpisodeRecord, PlanarTrajectory
from control.recorder import Recorder
from control.scene import set_impedance_gains
from control.schedules import ForceTransmission, VariableStiffness
from control.stepping import TorqueRateLimiter, count_rate_violations
from control.tasks import DesiredMotion

if TYPE_CHECKING:
    from control.episode import LiveLink, Testbed, _Plan

PACE_BATCH = 20  # real-time runs sleep every 20 steps (20 ms bursts), never behind the clock
ESTOP_HOLD = 0.5  # damping-only hold after an e-stop before the episode ends [s]
ESTOP_DAMPING = (200.0, 200.0, 200.0, 13.0, 13.0, 13.0)  # Cartesian damping hold [N s/m, Nm s/rad]


def run_loop(
    bed: Testbed,
    plan: _Plan,
    cfg: EpisodeConfig,
    task: DesiredMotion,
    reference: PlanarTrajectory | None,
    realtime: bool,
    live: LiveLink | None,
    rng: np.random.Generator | None,
) -> EpisodeRecord:
    """Simulate ``len(plan.target)`` steps; record them when ``reference`` is given."""
    m, d = bed.model, bed.data
    pa, ta = bed.arms["patient"], bed.arms["therapist"]
    recording = reference is not None
    n = len(plan.target)
    gains = _patient_gains(cfg)
    set_impedance_gains(m, pa, gains, cfg.safety.corrective_force_max)
    set_impedance_gains(m, ta, cfg.therapist_gains)
    noise = _torque_noise(cfg, n, m.nv, rng) if recording else None
    method = cfg.method if recording else "proposed"
    # baseline 2 transmits the estimate inside the loop; everyone else can catch up later
    live_estimate = method == "baseline2" or (live is not None and live.live_observer)
    deferred = n if (recording and not live_estimate) else 0
    obs = MomentumObserver(m, d, cfg.observer, noise, deferred_steps=deferred)
    obs.start(bed._restored_residual)
    bed.observer = obs
    mode = cfg.controller.rate_limit_mode
    active = mode == "active" or (mode == "auto" and realtime)
    limiter = TorqueRateLimiter(m, d, cfg.controller.torque_rate_limit, active=active)
    rec = Recorder(n, bed, task, plan, reference, cfg) if recording else None
    if rec is not None:
        rec.configure(deferred_observer=obs.deferred, track_torque=not active and not obs.deferred)
    pacer = DeadlinePacer(bed.dt, True, batch=PACE_BATCH)

    # ---- cached views and constants
    mocap_p = d.mocap_pos[pa.mocap]
    mocap_t, mquat_t = d.mocap_pos[ta.mocap], d.mocap_quat[ta.mocap]
    ctrl_p, ctrl_t = d.ctrl[pa.impedance], d.ctrl[ta.impedance]
    ctrl_motor = d.ctrl[pa.motors.start : ta.motors.stop]
    bias = d.qfrc_bias
    hpos_p, hpos_t = d.site_xpos[pa.handle_site], d.site_xpos[ta.handle_site]
    hquat_p = d.xquat[pa.handle_body]
    actvel_p = d.actuator_velocity[pa.impedance]
    actlen_p = d.actuator_length[pa.impedance]
    xfrc_p, xfrc_t = d.xfrc_applied[pa.handle_body], d.xfrc_applied[ta.handle_body]
    offset = ta.base - pa.base
    damp_t = np.asarray(cfg.therapist_gains.damping)
    tau_ns = np.zeros(m.nv)
    jac = bed.jac
    q_home = np.tile(np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]), 2)
    kn = cfg.controller.nullspace_stiffness
    dn = 2.0 * math.sqrt(kn)
    refresh = cfg.controller.nullspace_refresh
    bx, by = float(pa.base[0]), float(pa.base[1])
    tbx, tby = float(ta.base[0]), float(ta.base[1])
    pc = cfg.patient
    kh, dh, fmax = pc.stiffness, pc.damping, pc.max_force
    band = cfg.band_config
    ax, ay, l0 = band.anchor[0], band.anchor[1], band.rest_length
    f100, f200 = band.force_100, band.force_200
    spastic = pc.spasticity_gain > 0.0
    drive, pnoise, target, ff = plan.drive, plan.noise, plan.target, plan.feedforward
    therapist = plan.therapist
    busy = therapist.busy if therapist is not None else None
    b1 = VariableStiffness(cfg.baseline1, bed.dt) if method == "baseline1" else None
    b2 = ForceTransmission(cfg.baseline2, bed.dt) if method == "baseline2" else None
    b1_ids = list(range(pa.impedance.start, pa.impedance.start + 2))
    p_input = live.patient_input if live is not None else None
    t_input = live.therapist_input if live is not None else None
    callback = live.callback if live is not None else None
    every = live.every if live is not None else 0
    xde = plan.xd_e.tolist() if b1 is not None else None
    stiffness_xy = gains.stiffness[0]
    estop_at = -1
    stopped = False
    forces = bed.last_forces

    bed.status.update(phase="episode" if recording else "approach", step=0, n_steps=n)
    pacer.start()
    started = time.monotonic()
    k = 0
    while k < n:
        obs.update(k)
        if estop_at < 0:
            mocap_p[:] = target[k]
        mujoco.mj_step1(m, d)
        # therapist arm: follow the patient handle's pose (one step of link delay) and twist
        np.add(hpos_p, offset, out=mocap_t)
        mquat_t[:] = hquat_p
        np.multiply(damp_t, actvel_p, out=ctrl_t)
        if k % refresh == 0:
            _nullspace(jac, d, q_home, kn, dn, tau_ns)
        np.add(bias, tau_ns, out=ctrl_motor)
        # ---- patient side: set-point feed-forward and the method's schedule
        if estop_at >= 0:
            ctrl_p[:] = 0.0
        else:
            ctrl_p[:] = ff[k]
        x, y, _ = hpos_p.tolist()
        x -= bx
        y -= by
        vx, vy = float(actvel_p[0]), float(actvel_p[1])
        if b1 is not None and estop_at < 0:
            kk, dd = b1.step(math.hypot(float(actlen_p[0]), float(actlen_p[1])))
            stiffness_xy = kk
            for i in b1_ids:
                m.actuator_biasprm[i, 1] = -kk
                m.actuator_biasprm[i, 2] = -dd
            ctrl_p[0] = dd * xde[k][0]  # type: ignore[index]
            ctrl_p[1] = dd * xde[k][1]  # type: ignore[index]
        # ---- humans
        if p_input is None:
            dk = drive[k]
            fx, fy = dk[0] - kh * x - dh * vx, dk[1] - kh * y - dh * vy
            norm = math.hypot(fx, fy)
            if norm > fmax:
                fx, fy = fx * fmax / norm, fy * fmax / norm
            nk = pnoise[k]
            fx += nk[0]
            fy += nk[1]
            if spastic:
                sx, sy = spasticity(vx, vy, pc)
                fx += sx
                fy += sy
        else:
            fx, fy, _ = p_input.read()
        if estop_at >= 0:
            fx = fy = 0.0
        gx = gy = 0.0  # the band: tension only, piecewise linear (control.humans.band_force)
        dx, dy = ax - x, ay - y
        length = math.hypot(dx, dy)
        elong = (length - l0) / l0
        if elong > 0.0:
            mag = f100 * elong if elong <= 1.0 else f100 + (f200 - f100) * (elong - 1.0)
            gx, gy = mag * dx / length, mag * dy / length
        xfrc_p[0] = fx + gx
        xfrc_p[1] = fy + gy
        tx = ty = 0.0
        if busy is not None and busy[k] and estop_at < 0:
            hx, hy, _ = hpos_t.tolist()
            tx, ty = therapist.force(k, hx - tbx, hy - tby)  # type: ignore[union-attr]
        if t_input is not None:
            ex, ey, _ = t_input.read()
            tx += ex
            ty += ey
        xfrc_t[0] = tx
        xfrc_t[1] = ty
        if b2 is not None and estop_at < 0:
            ftx, fty = jac.pinv_jt[1, :2] @ obs.r[ta.dof]
            ctrl_p[0], ctrl_p[1] = b2.step(float(ftx), float(fty))
        if callback is not None:
            forces[0], forces[1], forces[2], forces[3], forces[4], forces[5] = (
                fx,
                fy,
                gx,
                gy,
                tx,
                ty,
            )
        if rec is not None:
            rec.store(k, fx, fy, gx, gy, tx, ty, stiffness_xy)
        limiter.step2()
        if rec is not None:
            rec.store_applied(k)
        if callback is not None and k % every == 0:
            bed.status["step"] = k
            bed.status["overruns"] = pacer.overruns
            command = callback(k, bed)
            if command == "resync":
                pacer.start()
            elif command == "stop":
                stopped = True
                k += 1
                break
            elif command == "estop" and estop_at < 0:
                estop_at = k
                _estop_gains(m, pa, ta, cfg)
        if estop_at >= 0 and (k - estop_at) * bed.dt >= ESTOP_HOLD:
            k += 1
            break
        if realtime:
            pacer.wait()
        k += 1
    bed.status.update(phase="idle", step=k)
    if not np.all(np.isfinite(d.qpos)):
        from control.errors import UnstableSimulation

        raise UnstableSimulation(f"non-finite joint state after {k} steps")
    if rec is None:
        return None  # type: ignore[return-value]
    violations = limiter.engaged
    if not active:
        violations = count_rate_violations(rec.applied_torques(k), limiter.max_delta)
    meta = {
        "overruns": pacer.overruns,
        "max_lag": pacer.max_lag,
        "overrun_histogram_s": np.bincount(
            np.asarray(pacer.overrun_steps, dtype=int) // 1000, minlength=11
        ).tolist()
        if pacer.overrun_steps
        else [],
        "torque_rate_limited_steps": violations,
        "torque_rate_limit_active": limiter.active,
        "interventions": therapist.interventions if therapist is not None else 0,
        "transmissions": b2.openings if b2 is not None else 0,
        "estopped": estop_at >= 0,
        "stopped": stopped,
        "realtime": realtime,
        "started_monotonic": started,  # time.monotonic(), comparable across processes [s]
        "ended_monotonic": time.monotonic(),
    }
    return rec.finish(k, meta)


def _patient_gains(cfg: EpisodeConfig):  # type: ignore[no-untyped-def]
    from control.episode import _episode_gains

    return _episode_gains(cfg)


def _estop_gains(m: mujoco.MjModel, pa, ta, cfg: EpisodeConfig) -> None:  # type: ignore[no-untyped-def]
    """Zero stiffness and a strong damping hold on both arms: they stop where they are."""
    from control.config import ImpedanceGains

    hold = ImpedanceGains((0.0,) * 6, ESTOP_DAMPING)
    for arm in (pa, ta):
        set_impedance_gains(m, arm, hold, cfg.safety.corrective_force_max)


def _nullspace(jac, d, q_home, kn, dn, out) -> None:  # type: ignore[no-untyped-def]
    """Null-space posture torque of both arms: N (k_n (q_home - q) - 2 sqrt(k_n) q')."""
    jac.refresh()
    posture = (kn * (q_home - d.qpos[:14]) - dn * d.qvel[:14]).reshape(2, 7, 1)
    out[:14] = (jac.nullspace @ posture).reshape(14)


def _torque_noise(cfg: EpisodeConfig, n: int, nv: int, rng: np.random.Generator | None):  # type: ignore[no-untyped-def]
    if cfg.observer.torque_noise == 0.0 or rng is None:
        return None
    return rng.standard_normal((n, nv)) * cfg.observer.torque_noise


def _per_second(steps: list[int], dt: float = 0.001) -> list[int]:
    """Overruns per second of episode (diagnostics of where the deadline was missed)."""
    if not steps:
        return []
    return np.bincount(np.asarray(steps, dtype=int) // int(round(1.0 / dt))).tolist()
