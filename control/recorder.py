"""Preallocated per-step storage for one episode and its conversion to an EpisodeRecord.

:meth:`Recorder.store` runs once per step, after the controllers and humans wrote their
outputs and before ``mj_step2``. It also copies what the *previous* step applied (the
actuator forces and joint torques), which ``mj_step2`` of that step computed and nothing has
overwritten since (``mj_step1`` does not touch them); :meth:`Recorder.close` copies the last
step's. One call per step instead of two.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from control.humans import ExternalInput
from control.link import LinkPaths
from control.observer import MomentumObserver
from control.plan import EpisodePlan
from control.record import EpisodeMeta, EpisodeRecord
from control.rig import Rig
from control.rowcopy import byte_view, row_bytes
from control.types import FloatArray


class Recorder:
    """Copies the step's state into preallocated arrays (a few row copies per step)."""

    def __init__(
        self,
        rig: Rig,
        plan: EpisodePlan,
        observer: MomentumObserver,
        nullspace_refresh: int,  # [steps]
        track_torque: bool,
        link: LinkPaths | None = None,
        therapist_input: ExternalInput | None = None,
    ) -> None:
        """``track_torque`` keeps the joint torques so the rate limit can be verified
        afterwards (needed when the observer is not deferred, which logs them anyway);
        ``link``: the simulated therapist link (None: the default one), ``therapist_input``:
        a browser therapist (their view ages go into ``therapist_input_age``)."""
        n, d, pa, ta = plan.n_steps, rig.data, rig.patient, rig.therapist
        self.rig, self.plan, self.observer = rig, plan, observer
        self.link, self.therapist_input = link, therapist_input
        self.refresh = nullspace_refresh
        self._sites, self._first = (pa.handle_site, ta.handle_site), pa.impedance.start
        self._deferred = observer.deferred
        logs = rig.logs  # reused between runs: every row read below is written first
        self.sites = logs.get("sites", (n, *d.site_xpos.shape))  # every site, one copy per step
        self.vel = logs.get("twists", (n, 12))
        # what step k-1 applied is stored in row k; close(n) writes row n (what step n-1 did)
        self.applied = logs.get("applied", (n + 1, 2))
        self.q = logs.get("q", (n, 14))
        self.residual = logs.get("residual", (n, 14))
        # the step's scalars as one tuple per step: fx, fy, gx, gy, tx, ty [N], K [N/m] (a list
        # store is cheaper than filling an array row from Python floats)
        self._scalars: list[tuple[float, ...]] = [()] * n
        self.pinv = logs.get("pinv", (n // self.refresh + 1, 2, 6, 7))
        self._torque = logs.get("torque", (n + 1, 14)) if track_torque else None  # row k: k-1's
        self._rows = self._byte_rows(d, self._first, ta.impedance.stop)

    def _byte_rows(self, d: Any, first: int, stop: int) -> tuple[tuple[Any, Any, int], ...]:
        """(log, source, row bytes) per array copied each step, as byte views (memcpy rows:
        control.rowcopy): sites, twists, joints, applied forces, then residual and torques
        when they are tracked."""
        pairs = [
            (self.sites, d.site_xpos),
            (self.vel, d.actuator_velocity[first:stop]),
            (self.q, d.qpos[: 2 * 7]),
            (self.applied, d.actuator_force[first : first + 2]),
        ]
        if not self._deferred:
            pairs.append((self.residual, self.observer.r))
        if self._torque is not None:
            pairs.append((self._torque, d.qfrc_actuator))
        return tuple((byte_view(log), byte_view(src), row_bytes(log)) for log, src in pairs)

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
        """Record step ``k`` (human forces patient f, band g, therapist t [N]; stiffness
        [N/m]) and what step k-1 applied (in row k of the applied logs)."""
        for log, source, w in self._rows:
            log[k * w : k * w + w] = source
        self._scalars[k] = (fx, fy, gx, gy, tx, ty, stiffness)
        if k % self.refresh == 0:
            self.pinv[k // self.refresh] = self.rig.jacobians.pinv_jt

    def human_forces(self, k: int) -> tuple[float, ...]:
        """Step ``k``'s human forces: patient, band, therapist (x, y each) [N]."""
        return self._scalars[k][:6]

    def close(self, n: int) -> None:
        """Copy what the last of ``n`` steps applied (call once, right after the run)."""
        self.applied[n] = self.rig.data.actuator_force[self._first : self._first + 2]
        if self._torque is not None:
            self._torque[n] = self.rig.data.qfrc_actuator

    def applied_torques(self, n: int) -> FloatArray:
        """Joint torques applied in steps 0..n-1, for the rate-limit check (call after
        :meth:`close`)."""
        if self._torque is not None:
            return self._torque[1 : n + 1]
        return self.observer.act_log[1:n]

    def final_residual(self, n: int) -> FloatArray:
        """The observer residual r after the last of ``n`` steps, (nv,) [Nm] (after finish)."""
        return self.residual[n - 1].copy()

    def finish(self, n: int, meta: EpisodeMeta) -> EpisodeRecord:
        """The first ``n`` recorded steps as an EpisodeRecord (base-frame positions; call
        after :meth:`close`)."""
        pa, ta, plan = self.rig.patient, self.rig.therapist, self.plan
        if self._deferred:
            self.residual[:n] = self.observer.residuals(n)
        idx = np.arange(n) // self.refresh
        est_p = np.einsum("kij,kj->ki", self.pinv[idx, 0], self.residual[:n, :7])
        est_t = np.einsum("kij,kj->ki", self.pinv[idx, 1], self.residual[:n, 7:])
        flat = itertools.chain.from_iterable(self._scalars[:n])  # fromiter: no shape discovery
        scalars = np.fromiter(flat, dtype=np.float64, count=7 * n).reshape(n, 7)
        h, zeros = scalars[:, :6], np.zeros((n, 1))
        received, age = self._over_link(est_t[:, :3], n)
        return EpisodeRecord(
            t=np.arange(n, dtype=np.float64) * self.rig.dt,
            x_e=plan.x_e[:n].copy(),
            x_r=plan.track_pos[:n].copy(),
            xd_r=plan.track_vel[:n].copy(),
            patient_pos=self.sites[:n, self._sites[0]] - pa.base,
            patient_vel=self.vel[:n, 0:3].copy(),
            therapist_pos=self.sites[:n, self._sites[1]] - ta.base,
            therapist_vel=self.vel[:n, 6:9].copy(),
            corrective_force=self.applied[1 : n + 1].copy(),
            patient_force=h[:, 0:2].copy(),
            band_force=h[:, 2:4].copy(),
            therapist_force=h[:, 4:6].copy(),
            f_ext_therapist=received,
            f_ext_therapist_true=np.hstack([h[:, 4:6], zeros]),
            f_ext_patient=est_p[:, :3],
            f_ext_patient_true=np.hstack([h[:, 0:2] + h[:, 2:4], zeros]),
            stiffness=scalars[:, 6].copy(),
            q_patient=self.q[:n, :7].copy(),
            q_therapist=self.q[:n, 7:].copy(),
            therapist_input_age=age,
            meta=meta,
        )

    def _over_link(self, estimate: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
        """The therapist-force estimate as the patient side received it, and the view age
        behind it per step [s] (the link's, plus a browser therapist's)."""
        age = np.zeros(n)
        if self.link is not None:
            estimate = self.link.received(estimate)
            age += self.link.view_age()[:n]
        if self.therapist_input is not None:
            age += self.therapist_input.view_age(n, self.rig.dt)
        return estimate, age


class NoRecording:
    """Stands in for the Recorder in unrecorded runs (the approach): stores nothing."""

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
        """Nothing to record."""
