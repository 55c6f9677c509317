"""Preallocated per-step storage for one episode and its conversion to an EpisodeRecord."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from control.config import EpisodeConfig
from control.observer import MomentumObserver
from control.record import EpisodeRecord, PlanarTrajectory
from control.tasks import DesiredMotion

if TYPE_CHECKING:
    from control.episode import Testbed, _Plan


class Recorder:
    """Copies the step's state into preallocated arrays (a few row copies per step)."""

    def __init__(
        self,
        n: int,
        bed: Testbed,
        task: DesiredMotion,
        plan: _Plan,
        reference: PlanarTrajectory | None,
        cfg: EpisodeConfig,
    ) -> None:
        d = bed.data
        self.bed, self.plan, self.task, self.cfg = bed, plan, task, cfg
        pa, ta = bed.arms["patient"], bed.arms["therapist"]
        self._sites = (pa.handle_site, ta.handle_site)
        self._views = (
            d.site_xpos,
            d.site_xpos,
            d.actuator_velocity[pa.impedance.start : ta.impedance.stop],
            d.actuator_force[pa.impedance.start : pa.impedance.start + 2],
            d.qpos[: 2 * 7],
        )
        self.refresh = cfg.controller.nullspace_refresh
        self._deferred = False
        self._torque: np.ndarray | None = None
        self.sites = np.zeros((n, *d.site_xpos.shape))  # every site, one copy per step
        self.vel = np.zeros((n, 12))
        self.corrective = np.zeros((n, 2))
        self.q = np.zeros((n, 14))
        self.residual = np.zeros((n, 14))
        self.humans = np.zeros((n, 6))
        self.stiffness = np.zeros(n)
        self.pinv = np.zeros((n // self.refresh + 1, 2, 6, 7))

    def store(
        self,
        k: int,
        fx: float,
        fy: float,
        gx: float,
        gy: float,
        tx: float,
        ty: float,
        stiffness: float,
    ) -> None:
        """Record step ``k`` (called after the controllers and humans wrote their outputs)."""
        sites, _, vel, _fc, q = self._views
        self.sites[k] = sites
        self.vel[k] = vel
        self.q[k] = q
        if not self._deferred:
            self.residual[k] = self._observer.r
        self.humans[k] = (fx, fy, gx, gy, tx, ty)
        self.stiffness[k] = stiffness
        if k % self.refresh == 0:
            j = k // self.refresh
            self.pinv[j] = self.bed.jac.pinv_jt

    @property
    def _observer(self) -> MomentumObserver:
        obs = self.bed.observer
        assert obs is not None, "the recorder runs inside an episode"
        return obs

    def configure(self, deferred_observer: bool, track_torque: bool) -> None:
        """Deferred observer: residuals come from the observer at the end. ``track_torque``
        keeps the joint torques so the rate limit can be verified afterwards."""
        self._deferred = deferred_observer
        if track_torque:
            self._torque = np.zeros_like(self.residual)

    def store_applied(self, k: int) -> None:
        """Record what step ``k`` applied (call after mj_step2: actuator forces exist then)."""
        self.corrective[k] = self._views[3]
        if self._torque is not None:
            self._torque[k] = self.bed.data.qfrc_actuator

    def applied_torques(self, n: int) -> np.ndarray:
        """Joint torques applied in steps 0..n-2 (or fewer), for the rate-limit check."""
        obs = self._observer
        if self._torque is not None:
            return self._torque[:n]
        return obs.act_log[1:n]

    def finish(self, n: int, meta: dict[str, Any]) -> EpisodeRecord:
        """The first ``n`` recorded steps as an EpisodeRecord (base-frame positions)."""
        pa, ta = self.bed.arms["patient"], self.bed.arms["therapist"]
        t = np.arange(n, dtype=np.float64) * self.bed.dt
        if self._deferred:
            self.residual[:n] = self._observer.residuals(n)
        idx = np.arange(n) // self.refresh
        est_p = np.einsum("kij,kj->ki", self.pinv[idx, 0], self.residual[:n, :7])
        est_t = np.einsum("kij,kj->ki", self.pinv[idx, 1], self.residual[:n, 7:])
        h = self.humans[:n]
        zeros = np.zeros((n, 1))
        meta = {**meta, **self._meta()}
        return EpisodeRecord(
            t=t,
            x_e=self.plan.x_e[:n].copy(),
            x_r=self.plan.track_pos[:n].copy(),
            xd_r=self.plan.track_vel[:n].copy(),
            patient_pos=self.sites[:n, self._sites[0]] - pa.base,
            patient_vel=self.vel[:n, 0:3].copy(),
            therapist_pos=self.sites[:n, self._sites[1]] - ta.base,
            therapist_vel=self.vel[:n, 6:9].copy(),
            corrective_force=self.corrective[:n].copy(),
            patient_force=h[:, 0:2].copy(),
            band_force=h[:, 2:4].copy(),
            therapist_force=h[:, 4:6].copy(),
            f_ext_therapist=est_t[:, :3],
            f_ext_therapist_true=np.hstack([h[:, 4:6], zeros]),
            f_ext_patient=est_p[:, :3],
            f_ext_patient_true=np.hstack([h[:, 0:2] + h[:, 2:4], zeros]),
            stiffness=self.stiffness[:n].copy(),
            q_patient=self.q[:n, :7].copy(),
            q_therapist=self.q[:n, 7:].copy(),
            meta=meta,
        )

    def _meta(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "method": cfg.method,
            "stage": cfg.stage,
            "seed": cfg.seed,
            "task": self.task.name,
            "duration": self.task.duration,
            "corners": self.task.corners.tolist(),
            "key_points": self.task.key_points.tolist(),
            "key_times": self.task.key_times.tolist(),
        }
