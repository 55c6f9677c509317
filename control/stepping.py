"""The second half of a MuJoCo step with a joint torque-rate limit.

``mj_step2`` is ``mj_fwdActuation -> mj_fwdAcceleration -> mj_fwdConstraint ->
mj_sensorAcc -> mj_checkAcc -> (warm start) -> mj_implicit`` for the implicitfast
integrator; :meth:`TorqueRateLimiter.step2` runs the same stages and, between actuation and
acceleration, limits how much each joint's total actuator torque may change per step
(Franka: 1000 Nm/s, i.e. 1 Nm per 1 ms cycle). The result is bit-identical to
``mj_step2`` whenever the limit is inactive (tested).

Batch (fast-paced) runs use *monitor* mode: plain ``mj_step2`` in the loop and
:func:`count_rate_violations` on the recorded torques afterwards; an episode whose count is 0
is bit-identical to one with the limiter active. Real-time runs keep it active.
"""

from __future__ import annotations

import mujoco
import numpy as np


class TorqueRateLimiter:
    """Bounds |tau_k - tau_{k-1}| per joint on ``qfrc_actuator``; counts limited steps."""

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, rate: float, active: bool = True
    ) -> None:
        self.model, self.data = model, data
        self.active = active
        self.max_delta = rate * float(model.opt.timestep)  # [Nm per step]
        self.previous = np.zeros(model.nv)
        self._delta = np.zeros(model.nv)
        self.engaged = 0  # steps in which the limit changed a torque
        self.primed = False

    def step2(self) -> None:
        """Finish the step begun by ``mj_step1`` with the torque-rate limit applied."""
        m, d = self.model, self.data
        if not self.active:
            mujoco.mj_step2(m, d)
            return
        mujoco.mj_fwdActuation(m, d)
        tau = d.qfrc_actuator
        if self.primed:
            delta = self._delta
            np.subtract(tau, self.previous, out=delta)
            if delta.max() > self.max_delta or delta.min() < -self.max_delta:
                np.clip(self._delta, -self.max_delta, self.max_delta, out=self._delta)
                np.add(self.previous, self._delta, out=tau)
                self.engaged += 1
        self.previous[:] = tau
        self.primed = True
        mujoco.mj_fwdAcceleration(m, d)
        mujoco.mj_fwdConstraint(m, d)
        mujoco.mj_sensorAcc(m, d)
        mujoco.mj_checkAcc(m, d)
        d.qacc_warmstart[:] = d.qacc
        mujoco.mj_implicit(m, d)


def count_rate_violations(torques: np.ndarray, max_delta: float) -> int:
    """Steps whose joint torque changed by more than ``max_delta`` [Nm] on any joint.

    ``torques`` has shape (n, nv): the actuator torque of consecutive steps. Used in monitor
    mode (batch runs), where the limiter is not in the loop, to prove it would not have acted.
    """
    if len(torques) < 2:
        return 0
    jumps = np.abs(np.diff(torques, axis=0)).max(axis=1)
    return int(np.count_nonzero(jumps > max_delta + 1e-9))
