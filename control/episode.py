"""The 1 kHz episode runner: one therapy episode on the two-Panda testbed.

Each control cycle is ``observer -> patient target -> mj_step1 -> controllers, humans,
schedules -> record -> mj_step2``: the controllers see the state of this step, not of the
previous one (robot_spec.md 3.3). The Cartesian spring-dampers of both arms are evaluated by
MuJoCo site actuators (exactly f = K(x_d - x) + D(xdot_d - xdot), see models/scene.xml);
Python writes the set-points, the gravity/Coriolis compensation (qfrc_bias) plus the
null-space posture torque into the joint motors, the human forces, and the baselines'
schedules. Joint torques are clamped to the Panda limits by MuJoCo (joint
``actuatorfrcrange``); the torque rate is bounded in :mod:`control.stepping`.

Patient side (methods):
  proposed, reproduced: track the given reference x_r with K_P, D_P;
  baseline1: track x_e with the variable stiffness of :class:`VariableStiffness`;
  baseline2: zero planar impedance; the therapist's estimated force is transmitted.
Therapist side: tracks the patient handle's pose and twist with K_Th, D_Th over a link with
one control step (1 ms) of delay.

Each episode starts from a cached snapshot taken after a minimum-jerk approach from home to
x_e(0) and a hold there with band and patient active (deterministic, no noise), so every
episode of a stage starts from the same state and differs only by its seeded noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from control.config import EpisodeConfig, ImpedanceGains
from control.errors import ConfigError, UnstableSimulation
from control.humans import ExternalInput, SimulatedTherapist, patient_drive
from control.observer import JacobianCache, MomentumObserver
from control.record import EpisodeRecord, PlanarTrajectory
from control.scene import SIDES, ArmIndex, load_scene, reset_home
from control.tasks import TASK_HEIGHT, DesiredMotion

FloatArray = NDArray[np.float64]
#: Methods in which the (simulated) therapist acts: via-points (proposed) or transmission (B2).
THERAPIST_METHODS = ("proposed", "baseline2")
#: Live callback: called every ``LiveLink.every`` steps with (step, testbed); may return
#: "stop", "estop", "resync" (re-anchor the pacer after a pause) or None.
LiveCallback = Callable[[int, "Testbed"], str | None]


@dataclass
class LiveLink:
    """Hooks a worker process uses while an episode runs (all optional)."""

    callback: LiveCallback | None = None
    every: int = 10  # [steps]
    patient_input: ExternalInput | None = None  # browser patient (replaces the simulated one)
    therapist_input: ExternalInput | None = None  # browser therapist (adds to the simulated one)
    live_observer: bool = False  # run the observer recursion every step (else deferred/caught up)


@dataclass
class _Plan:
    """Per-step inputs of one simulated run, n steps (base frame unless noted)."""

    target: FloatArray  # (n, 3) patient target position, world frame
    feedforward: FloatArray  # (n, 6) patient impedance ctrl: D * xdot_d
    track_pos: FloatArray  # (n, 2) what the patient arm tracks
    track_vel: FloatArray  # (n, 2)
    drive: list[list[float]]  # (n, 2) patient K_h x_pref + D_h v_pref
    noise: list[list[float]]  # (n, 2) patient noise force [N]
    x_e: FloatArray  # (n, 2) desired motion
    xd_e: FloatArray  # (n, 2)
    therapist: SimulatedTherapist | None = None


class Testbed:
    """One MuJoCo model/data pair and its controllers; the single owner of its MjData."""

    __test__ = False  # not a pytest test class

    def __init__(self, cfg: EpisodeConfig | None = None) -> None:
        cfg = cfg or EpisodeConfig()
        self.plant = cfg.plant
        self.model = load_scene(cfg.plant)
        self.data = mujoco.MjData(self.model)
        self.arms = {side: ArmIndex.from_model(self.model, side) for side in SIDES}
        self.dt = float(self.model.opt.timestep)
        self.jac = JacobianCache(self.model, self.data, [self.arms[side] for side in SIDES])
        self._snapshots: dict[tuple[Any, ...], tuple[FloatArray, ...]] = {}
        self.status: dict[str, Any] = {"step": 0, "phase": "idle"}
        self.last_forces = np.zeros(6)  # patient human xy, band xy, therapist xy [N]
        self.observer: MomentumObserver | None = None  # the running episode's observer
        self._restored_residual = np.zeros(self.model.nv)

    # ---------------------------------------------------------------- public API
    def run_episode(
        self,
        task: DesiredMotion,
        cfg: EpisodeConfig,
        reference: PlanarTrajectory | None = None,
        *,
        realtime: bool = False,
        live: LiveLink | None = None,
    ) -> EpisodeRecord:
        """Run one episode of ``task``; ``reference`` is x_r (default x_e).

        ``realtime`` paces the loop to the wall clock by deadline (overruns are counted in
        ``record.meta``); otherwise it runs as fast as possible. Raises ConfigError for a
        reference that fails validation and UnstableSimulation for a non-finite state.
        """
        if self.plant != cfg.plant:
            raise ConfigError("this Testbed was built for another PlantConfig; make a new one")
        t = task.time_grid(self.dt)
        reference = reference or desired_reference(task, self.dt)
        validate_reference(reference, t, self.arms["patient"].base, cfg)
        self._restore(self._snapshot(task, cfg))
        rng = np.random.default_rng(cfg.seed)
        plan = self._episode_plan(task, cfg, reference, t, rng)
        return self._simulate(plan, cfg, task, reference, realtime, live, rng)

    def prepare(self, task: DesiredMotion, cfg: EpisodeConfig) -> None:
        """Compute (and cache) the start snapshot of ``task`` under ``cfg`` ahead of time, so
        the first real-time episode does not begin with a burst of unpaced simulation."""
        self._snapshot(task, cfg)

    # ---------------------------------------------------------------- set-up
    def _snapshot(self, task: DesiredMotion, cfg: EpisodeConfig) -> tuple[FloatArray, ...]:
        key = (
            task.corners.tobytes(),
            task.duration,
            cfg.patient,
            cfg.band_config,
            cfg.patient_gains,
            cfg.therapist_gains,
            cfg.observer,
            cfg.approach_time,
            cfg.hold_time,
            cfg.controller,
        )
        if key not in self._snapshots:
            self._snapshots[key] = self._approach(task, cfg)
        return self._snapshots[key]

    def _approach(self, task: DesiredMotion, cfg: EpisodeConfig) -> tuple[FloatArray, ...]:
        reset_home(self.model, self.data)
        pcfg = replace(cfg, method="proposed", seed=0, therapist=None)
        plan = self._approach_plan(task, pcfg)
        self._simulate(plan, pcfg, task, None, False, None, None)
        d = self.data
        return (
            d.qpos.copy(),
            d.qvel.copy(),
            d.qacc_warmstart.copy(),
            d.mocap_pos.copy(),
            d.mocap_quat.copy(),
            self._observer_state(),
        )

    def _observer_state(self) -> FloatArray:
        obs = self.observer
        return np.zeros(self.model.nv) if obs is None else obs.r.copy()

    def _restore(self, snap: tuple[FloatArray, ...]) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = snap[0], snap[1], snap[2]
        d.mocap_pos[:], d.mocap_quat[:] = snap[3], snap[4]
        self._restored_residual = snap[5]
        mujoco.mj_forward(self.model, d)

    def _approach_plan(self, task: DesiredMotion, cfg: EpisodeConfig) -> _Plan:
        """Minimum-jerk approach from the current handle position to x_e(0), then a hold."""
        base = self.arms["patient"].base
        start = self.data.site_xpos[self.arms["patient"].handle_site][:2] - base[:2]
        goal = task.corners[0]
        n_move = int(round(cfg.approach_time / self.dt))
        n = n_move + int(round(cfg.hold_time / self.dt)) + 1
        u = np.clip(np.arange(n) / n_move, 0.0, 1.0)
        s = u**3 * (10 - 15 * u + 6 * u**2)
        ds = 30 * u**2 * (1 - u) ** 2 / cfg.approach_time
        pos = start + s[:, None] * (goal - start)
        vel = ds[:, None] * (goal - start)
        hold = (u >= 1.0)[:, None]
        pref0 = patient_drive(task, np.zeros(1), cfg.patient, None).preferred[0]
        pref, pvel = np.where(hold, pref0, pos), np.where(hold, 0.0, vel)
        drive = cfg.patient.stiffness * pref + cfg.patient.damping * pvel
        return self._plan(pos, vel, cfg.patient_gains, drive, np.zeros((n, 2)), pos, vel)

    def _episode_plan(
        self,
        task: DesiredMotion,
        cfg: EpisodeConfig,
        ref: PlanarTrajectory,
        t: FloatArray,
        rng: np.random.Generator,
    ) -> _Plan:
        x_e, xd_e, _ = task.sample(t)
        on_desired = cfg.method == "baseline1"
        pos, vel = (x_e, xd_e) if on_desired else (ref.position, ref.velocity)
        pd = patient_drive(task, t, cfg.patient, rng)
        plan = self._plan(pos, vel, _episode_gains(cfg), pd.drive, pd.noise, x_e, xd_e)
        if cfg.therapist is not None and cfg.method in THERAPIST_METHODS:
            plan.therapist = SimulatedTherapist(task, cfg.therapist, self.dt, len(t))
        return plan

    def _plan(
        self,
        pos: FloatArray,
        vel: FloatArray,
        gains: ImpedanceGains,
        drive: FloatArray,
        noise: FloatArray,
        x_e: FloatArray,
        xd_e: FloatArray,
    ) -> _Plan:
        base = self.arms["patient"].base
        target = np.empty((len(pos), 3))
        target[:, :2] = pos + base[:2]
        target[:, 2] = base[2] + TASK_HEIGHT
        ff = np.zeros((len(pos), 6))
        ff[:, :2] = np.asarray(gains.damping[:2]) * vel
        return _Plan(target, ff, pos, vel, drive.tolist(), noise.tolist(), x_e, xd_e)

    # ---------------------------------------------------------------- the loop
    def _simulate(
        self,
        plan: _Plan,
        cfg: EpisodeConfig,
        task: DesiredMotion,
        reference: PlanarTrajectory | None,
        realtime: bool,
        live: LiveLink | None,
        rng: np.random.Generator | None,
    ) -> EpisodeRecord:
        from control.loop import run_loop  # the hot loop lives in its own module

        return run_loop(self, plan, cfg, task, reference, realtime, live, rng)


def _episode_gains(cfg: EpisodeConfig) -> ImpedanceGains:
    if cfg.method == "baseline2":
        k, d = cfg.patient_gains.stiffness, cfg.patient_gains.damping
        return ImpedanceGains((0.0, 0.0, *k[2:]), (0.0, 0.0, *d[2:]))
    return cfg.patient_gains


def desired_reference(task: DesiredMotion, dt: float = 0.001) -> PlanarTrajectory:
    """x_r = x_e sampled on the episode grid (iteration 0 of Algorithm 1)."""
    t = task.time_grid(dt)
    pos, vel, _ = task.sample(t)
    return PlanarTrajectory(t, pos, vel)


def validate_reference(
    ref: PlanarTrajectory, t: FloatArray, base: FloatArray, cfg: EpisodeConfig
) -> None:
    """Worker-side safety check of a reference; ConfigError names the failed bound."""
    if ref.t.shape != t.shape or not np.allclose(ref.t, t, atol=1e-9):
        raise ConfigError(
            f"reference must be sampled on the episode grid: {len(t)} samples at "
            f"{t[1] - t[0]:.4f} s from 0 to {t[-1]:.3f} s; got {len(ref.t)} samples"
        )
    if not (np.all(np.isfinite(ref.position)) and np.all(np.isfinite(ref.velocity))):
        raise ConfigError("reference contains NaN or inf")
    lo, hi = np.asarray(cfg.safety.workspace_low[:2]), np.asarray(cfg.safety.workspace_high[:2])
    if np.any(ref.position < lo) or np.any(ref.position > hi):
        raise ConfigError(
            f"reference leaves the workspace x in [{lo[0]}, {hi[0]}] m, y in [{lo[1]}, {hi[1]}] m"
            f" (found x in [{ref.position[:, 0].min():.3f}, {ref.position[:, 0].max():.3f}],"
            f" y in [{ref.position[:, 1].min():.3f}, {ref.position[:, 1].max():.3f}])"
        )
    speed = float(np.linalg.norm(ref.velocity, axis=1).max())
    if speed > cfg.safety.max_reference_speed:
        raise ConfigError(
            f"reference speed {speed:.3f} m/s exceeds max_reference_speed "
            f"{cfg.safety.max_reference_speed} m/s"
        )


def check_finite(data: mujoco.MjData, step: int) -> None:
    """Raise UnstableSimulation if the state is not finite."""
    if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
        raise UnstableSimulation(f"non-finite joint state at step {step}")
