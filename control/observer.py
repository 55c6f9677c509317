"""Joint-torque momentum observer and the handle Jacobian cache of both arms.

Observer (De Luca's generalized-momentum residual, discrete form). With p = M q' and the
equations of motion M q'' + b = tau + tau_ext (b = qfrc_bias), one step of the integrator
gives M_{k-1} (q'_k - q'_{k-1}) = h (tau + tau_ext - b)_{k-1}, so the residual

    r_k = (1 - K_O h) r_{k-1} + K_O [ M_{k-1} (q'_k - q'_{k-1}) - h (tau_J + tau_pass - b)_{k-1} ]

is tau_ext low-passed at K_O [1/s]. tau_J is the robot's own actuator torque (impedance
actuators and motors) plus joint damping; human forces enter only through tau_ext, so the
observer sees exactly what a Panda's ``tau_ext_hat_filtered`` would. The Cartesian estimate
at the handle is F = pinv(J^T) r (``O_F_ext_hat_K``-like). Realism options: a mass-model
error (M and b scaled by 1 + e) and Gaussian joint-torque noise.

:meth:`MomentumObserver.update` must be called right before ``mj_step1``: then ``qM``,
``qfrc_bias``, ``qfrc_passive`` and ``qfrc_actuator`` still describe step k-1 while
``qvel`` is already q'_k.
"""

from __future__ import annotations

import mujoco
import numpy as np

from control.config import ObserverConfig
from control.scene import ArmIndex
from control.types import FloatArray


class MomentumObserver:
    """Residual r (nv,) of all joints; one instance per MjData.

    ``deferred=True`` (batch runs that do not need the estimate inside the loop) stores the
    per-step inputs of the recursion and evaluates it afterwards in one vectorised filter
    (:meth:`residuals`); the result is the same recursion, to rounding.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        cfg: ObserverConfig,
        noise: FloatArray | None = None,
        deferred_steps: int = 0,
    ) -> None:
        self.model, self.data = model, data
        nv = model.nv
        self.h = float(model.opt.timestep)
        self.gain = cfg.gain
        self.decay = 1.0 - cfg.gain * self.h
        self.scale = 1.0 + cfg.mass_error
        self.noise = noise  # (T, nv) torque noise [Nm] or None
        self.r = np.zeros(nv)
        self.r0 = np.zeros(nv)
        self._qvel_prev = data.qvel.copy()
        self._dq = np.zeros(nv)
        self._mdq = np.zeros(nv)
        self._w = np.zeros(nv)
        self.deferred = deferred_steps > 0
        self._caught_up = 0  # deferred mode: updates already folded into ``r``
        if self.deferred:
            shape = (deferred_steps, nv)
            self.mdq_log, self.act_log = np.zeros(shape), np.zeros(shape)
            self.passive_log, self.bias_log = np.zeros(shape), np.zeros(shape)

    def start(self, residual: FloatArray) -> None:
        """Begin from residual ``residual`` (e.g. the converged value of the approach)."""
        self.r[:] = residual
        self.r0[:] = residual
        self._qvel_prev[:] = self.data.qvel

    def update(self, k: int = 0) -> None:
        """Advance the residual by one step (call before ``mj_step1``)."""
        d = self.data
        np.subtract(d.qvel, self._qvel_prev, out=self._dq)
        mujoco.mj_mulM(self.model, d, self._mdq, self._dq)
        self._qvel_prev[:] = d.qvel
        if self.deferred:
            self.mdq_log[k] = self._mdq
            self.act_log[k] = d.qfrc_actuator
            self.passive_log[k] = d.qfrc_passive
            self.bias_log[k] = d.qfrc_bias
            return
        w = self._w
        np.add(d.qfrc_actuator, d.qfrc_passive, out=w)
        if self.scale != 1.0:
            w -= self.scale * d.qfrc_bias
            self._mdq *= self.scale
        else:
            w -= d.qfrc_bias
        if self.noise is not None:
            w += self.noise[min(k, len(self.noise) - 1)]
        w *= -self.h
        w += self._mdq
        w *= self.gain
        self.r *= self.decay
        self.r += w

    def catch_up(self, k: int) -> FloatArray:
        """Deferred mode: fold updates up to ``k`` into ``r`` (for live views); returns r."""
        if not self.deferred or k < self._caught_up:
            return self.r
        from scipy.signal import lfilter

        lo, hi = self._caught_up, k + 1
        torque = self.act_log[lo:hi] + self.passive_log[lo:hi] - self.scale * self.bias_log[lo:hi]
        if self.noise is not None:
            torque = torque + self.noise[lo:hi]
        drive = self.gain * (self.scale * self.mdq_log[lo:hi] - self.h * torque)
        out, _ = lfilter(
            [1.0], [1.0, -self.decay], drive, axis=0, zi=(self.decay * self.r)[None, :]
        )
        self.r[:] = out[-1]
        self._caught_up = hi
        return self.r

    def residuals(self, n: int) -> FloatArray:
        """r after each of the first ``n`` updates, shape (n, nv) (deferred mode)."""
        from scipy.signal import lfilter

        torque = self.act_log[:n] + self.passive_log[:n] - self.scale * self.bias_log[:n]
        if self.noise is not None:
            torque = torque + self.noise[:n]
        drive = self.gain * (self.scale * self.mdq_log[:n] - self.h * torque)
        zi = (self.decay * self.r0)[None, :]
        out, _ = lfilter([1.0], [1.0, -self.decay], drive, axis=0, zi=zi)
        return np.asarray(out)


class JacobianCache:
    """Handle Jacobians of both arms, pinv(J^T) and the null-space projectors, refreshed together.

    ``jacobian[i]`` (6, 7), ``pinv_jt[i]`` (6, 7) with F = pinv(J^T) tau, and ``nullspace[i]``
    (7, 7) = I - J^T pinv(J^T), for arm i in ``arms`` order (one batched solve per refresh).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, arms: list[ArmIndex]) -> None:
        self.model, self.data, self.arms = model, data, arms
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        n = len(arms)
        self.jacobian = np.zeros((n, 6, 7))
        self.pinv_jt = np.zeros((n, 6, 7))
        self.nullspace = np.tile(np.eye(7), (n, 1, 1))
        self._eye = np.tile(np.eye(7), (n, 1, 1))

    def refresh(self) -> None:
        """Recompute J at the handles (after mj_step1 / mj_forward) and the derived matrices."""
        for i, arm in enumerate(self.arms):
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, arm.handle_site)
            self.jacobian[i, :3] = self._jacp[:, arm.dof]
            self.jacobian[i, 3:] = self._jacr[:, arm.dof]
        j = self.jacobian
        jt = j.transpose(0, 2, 1)
        self.pinv_jt[:] = np.linalg.solve(j @ jt, j)
        np.subtract(self._eye, jt @ self.pinv_jt, out=self.nullspace)
