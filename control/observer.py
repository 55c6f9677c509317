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

:meth:`MomentumObserver.update` must be called right before ``mj_step1``: then ``M``,
``qfrc_bias``, ``qfrc_passive`` and ``qfrc_actuator`` still describe step k-1 while
``qvel`` is already q'_k. Deferred, one update is five row copies (q', M and the three
torques); M_{k-1} (q'_k - q'_{k-1}) is formed afterwards for all steps at once by
:class:`InertiaProducts`, in ``mj_mulM``'s own order of operations, so it equals what the
in-loop ``mj_mulM`` gives bit for bit (tested).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from control.config import ObserverConfig
from control.rowcopy import LogBuffers, byte_view, row_bytes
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
        buffers: LogBuffers | None = None,
    ) -> None:
        """``buffers``: where a deferred observer keeps its logs (the rig's, reused between
        runs; default fresh arrays)."""
        self.model, self.data = model, data
        nv = model.nv
        self.h = float(model.opt.timestep)
        self.gain = cfg.gain
        self.decay = 1.0 - cfg.gain * self.h
        self.scale = 1.0 + cfg.mass_error
        self.noise = noise  # (T, nv) torque noise [Nm] or None
        self.r = np.zeros(nv)
        self.r0 = np.zeros(nv)
        # MjData views bound once (each attribute access builds a new array)
        self._qvel, self._inertia = data.qvel, data.M
        self._torques = data.qfrc_actuator, data.qfrc_passive, data.qfrc_bias
        self._qvel_prev = data.qvel.copy()
        self._qvel_bytes = byte_view(self._qvel_prev), byte_view(self._qvel)  # (to, from)
        self._dq = np.zeros(nv)
        self._mdq = np.zeros(nv)
        self._w = np.zeros(nv)
        # the recursion's factors as vectors: an array times a same-shape array skips the
        # scalar conversion of array * float (about half the cost per call), same products
        self._factors = np.full(nv, -self.h), np.full(nv, self.gain), np.full(nv, self.decay)
        self.deferred = deferred_steps > 0
        self._caught_up = 0  # deferred mode: updates already folded into ``r``
        if self.deferred:
            self._log_into(buffers or LogBuffers(), deferred_steps)

    def _log_into(self, buffers: LogBuffers, n: int) -> None:
        """Deferred mode: the logs of ``n`` updates (from ``buffers``) and their byte views."""
        nv, model = self.model.nv, self.model
        self.qvel_log, self.inertia_log = (
            buffers.get("qvel", (n, nv)),
            buffers.get("M", (n, model.nM)),
        )
        self.act_log, self.passive_log = (
            buffers.get("act", (n, nv)),
            buffers.get("passive", (n, nv)),
        )
        self.bias_log = buffers.get("bias", (n, nv))
        self._products = buffers.helper("inertia products", lambda: InertiaProducts(model))
        logs = self.qvel_log, self.act_log, self.passive_log, self.bias_log
        sources = (self._qvel, *self._torques)
        self._row_bytes = row_bytes(self.qvel_log), row_bytes(self.inertia_log)
        self._byte_logs = tuple(byte_view(a) for a in (*logs, self.inertia_log))
        self._byte_sources = tuple(byte_view(a) for a in (*sources, self._inertia))

    def start(self, residual: FloatArray) -> None:
        """Begin from residual ``residual`` (e.g. the converged value of the approach)."""
        self.r[:] = residual
        self.r0[:] = residual
        self._qvel_prev[:] = self._qvel

    def update(self, k: int = 0) -> None:
        """Advance the residual by one step (call before ``mj_step1``)."""
        self.step_function()(k)

    def step_function(self) -> Callable[[int], None]:
        """What the loop calls each step (bound once): :meth:`log` when deferred, else
        :meth:`advance`."""
        return self.log if self.deferred else self.advance

    def log(self, k: int) -> None:
        """Deferred mode: store update ``k``'s inputs (q'_k, M_{k-1} and the torques of k-1)."""
        qvel, act, passive, bias, inertia = self._byte_logs  # byte copies: control.rowcopy
        qvel_s, act_s, passive_s, bias_s, inertia_s = self._byte_sources
        w, w_m = self._row_bytes
        lo, hi = k * w, k * w + w
        qvel[lo:hi] = qvel_s
        act[lo:hi] = act_s
        passive[lo:hi] = passive_s
        bias[lo:hi] = bias_s
        inertia[k * w_m : k * w_m + w_m] = inertia_s

    def advance(self, k: int) -> None:
        """Live mode: run the recursion for update ``k``."""
        qvel, (act, passive, bias), w = self._qvel, self._torques, self._w
        neg_h, gain, decay = self._factors
        np.subtract(qvel, self._qvel_prev, self._dq)
        mujoco.mj_mulM(self.model, self.data, self._mdq, self._dq)
        previous, current = self._qvel_bytes
        previous[:] = current  # a byte copy (control.rowcopy)
        np.add(act, passive, w)
        if self.scale != 1.0:
            w -= self.scale * bias
            self._mdq *= self.scale
        else:
            w -= bias
        if self.noise is not None:
            w += self.noise[min(k, len(self.noise) - 1)]
        w *= neg_h
        w += self._mdq
        w *= gain
        self.r *= decay
        self.r += w

    def catch_up(self, k: int) -> FloatArray:
        """Deferred mode: fold updates up to ``k`` into ``r`` (for live views); returns r."""
        if not self.deferred or k < self._caught_up:
            return self.r
        lo, hi = self._caught_up, k + 1
        self.r[:] = self._filter(lo, hi, self.decay * self.r)[-1]
        self._caught_up = hi
        return self.r

    def residuals(self, n: int) -> FloatArray:
        """r after each of the first ``n`` updates, shape (n, nv) (deferred mode)."""
        return self._filter(0, n, self.decay * self.r0)

    def _filter(self, lo: int, hi: int, zi: FloatArray) -> FloatArray:
        """The recursion over updates lo..hi-1 from the logs, started from state ``zi``."""
        from scipy.signal import lfilter

        torque = self.act_log[lo:hi] + self.passive_log[lo:hi] - self.scale * self.bias_log[lo:hi]
        if self.noise is not None:
            torque = torque + self.noise[lo:hi]
        drive = self.gain * (self.scale * self.inertia_products(lo, hi) - self.h * torque)
        out, _ = lfilter([1.0], [1.0, -self.decay], drive, axis=0, zi=zi[None, :])
        return np.asarray(out)

    def inertia_products(self, lo: int, hi: int) -> FloatArray:
        """M_{k-1} (q'_k - q'_{k-1}) of the logged updates lo..hi-1, shape (hi - lo, nv)."""
        qvel = self.qvel_log
        before = qvel[lo - 1 : hi - 1] if lo > 0 else np.vstack([self._qvel_prev, qvel[: hi - 1]])
        return self._products(self.inertia_log[lo:hi], qvel[lo:hi] - before)


class InertiaProducts:
    """M_t v_t for many rows t at once, equal to ``mj_mulM`` row by row, bit for bit.

    ``mj_mulM`` (``mju_mulSymVecSparse``) builds each element res[j] as a sum of products
    M[j, c] v[c] in a fixed order: the diagonal, then row j's stored lower triangle from the
    diagonal outward, then column j of every later row. Each element's products are added in
    that order here too: term s of every element that has one, for all rows t at a time.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        terms: list[list[tuple[int, int]]] = [[] for _ in range(model.nv)]  # (M entry, dof)
        for i in range(model.nv):
            adr, diag = int(model.M_rowadr[i]), int(model.M_rownnz[i]) - 1
            terms[i].append((adr + diag, i))
            for entry in range(adr + diag - 1, adr - 1, -1):
                j = int(model.M_colind[entry])
                terms[i].append((entry, j))  # strict lower, into res[i]
                terms[j].append((entry, i))  # strict upper, into res[j]
        self.nv = model.nv
        self.terms: list[tuple[NDArray[np.intp], ...]] = []  # (elements, entries, dofs) per term
        for s in range(max(len(t) for t in terms)):
            rows = [(j, *t[s]) for j, t in enumerate(terms) if len(t) > s]
            self.terms.append(tuple(np.array(column) for column in zip(*rows, strict=True)))

    def __call__(self, inertia: FloatArray, vectors: FloatArray) -> FloatArray:
        """``inertia`` (T, nM) rows of MjData.M, ``vectors`` (T, nv); returns (T, nv) (a
        transposed view: the terms are gathered as whole rows of the transposed logs)."""
        by_entry, by_dof = np.ascontiguousarray(inertia.T), np.ascontiguousarray(vectors.T)
        _, entries, dofs = self.terms[0]  # the diagonal: every element
        out = by_entry[entries] * by_dof[dofs]
        for elements, entries, dofs in self.terms[1:]:
            product = by_entry[entries] * by_dof[dofs]
            if len(elements) == self.nv:
                out += product
            else:
                out[elements] += product
        return out.T


class JacobianCache:
    """Handle Jacobians of both arms, pinv(J^T) and the null-space projectors, refreshed together.

    ``jacobian[i]`` (6, 7), ``pinv_jt[i]`` (6, 7) with F = pinv(J^T) tau, and ``nullspace[i]``
    (7, 7) = I - J^T pinv(J^T), for arm i in ``arms`` order (one batched solve per refresh).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, arms: list[ArmIndex]) -> None:
        self.model, self.data = model, data
        n = len(arms)
        full = np.zeros((n, 6, model.nv))  # mj_jacSite's rows (translation, rotation) per arm
        # per arm: where mj_jacSite writes, the arm's own columns of that, and its site
        self._sites = [
            (full[i, :3], full[i, 3:], full[i, :, arm.dof], arm.handle_site)
            for i, arm in enumerate(arms)
        ]
        self.jacobian = np.zeros((n, 6, 7))
        self.pinv_jt = np.zeros((n, 6, 7))
        self.nullspace = np.tile(np.eye(7), (n, 1, 1))
        self._eye = np.tile(np.eye(7), (n, 1, 1))
        self._jjt = np.zeros((n, 6, 6))
        self._projector = np.zeros((n, 7, 7))

    def refresh(self) -> None:
        """Recompute J at the handles (after mj_step1 / mj_forward) and the derived matrices."""
        m, d, j = self.model, self.data, self.jacobian
        for i, (jacp, jacr, own, site) in enumerate(self._sites):
            mujoco.mj_jacSite(m, d, jacp, jacr, site)
            j[i] = own
        jt = j.transpose(0, 2, 1)
        np.matmul(j, jt, out=self._jjt)
        self.pinv_jt[:] = np.linalg.solve(self._jjt, j)
        np.matmul(jt, self.pinv_jt, out=self._projector)
        np.subtract(self._eye, self._projector, out=self.nullspace)
