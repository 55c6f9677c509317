"""The Cartesian impedance law in plain Python: the reference the compiled path is checked against.

tau = J^T [K (x_d - x) + D (xdot_d - J q')] + qfrc_bias + N (k_n (q_n - q) - 2 sqrt(k_n) q'),
then rate-limited and clipped to the joint torque limits. J is the 6x7 handle Jacobian; the
rotational error is the rotation vector of q_d * conj(q) in the world frame (shortest path,
the same for q_d and -q_d). Plain J^T impedance, not operational space: the paper's closed
loop (Sec. IV-A, eq. (1): M_C xdd + c_C + g_C = f_cmp + f_ctrl + f_ext) is J^T impedance, and
with it K, D are the stiffness and damping the human feels. Operational-space control would
scale them by the apparent mass Lambda (4-14 kg over the triangle here), so the felt K_P,xy
= 200 N/m would become 850-2750 N/m, varying with pose and direction.

The episode runner evaluates the spring-damper part with MuJoCo site actuators
(models/scene.xml) for speed; ``tests/control/test_impedance.py`` proves both give the same
joint torques.
"""

from __future__ import annotations

import mujoco
import numpy as np

from control.config import ImpedanceGains
from control.scene import ArmIndex
from control.types import HOME_Q, FloatArray

TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # [Nm]


def orientation_error(q_desired: FloatArray, q_actual: FloatArray) -> FloatArray:
    """Rotation vector (3,) [rad] taking ``q_actual`` to ``q_desired`` (world frame, wxyz)."""
    conj = np.zeros(4)
    mujoco.mju_negQuat(conj, np.asarray(q_actual, dtype=float))
    diff = np.zeros(4)
    mujoco.mju_mulQuat(diff, np.asarray(q_desired, dtype=float), conj)
    out = np.zeros(3)
    mujoco.mju_quat2Vel(out, diff, 1.0)
    return out


def handle_jacobian(model: mujoco.MjModel, data: mujoco.MjData, arm: ArmIndex) -> FloatArray:
    """6x7 Jacobian of the handle site (translation rows first) for ``arm``."""
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, arm.handle_site)
    return np.vstack([jacp[:, arm.dof], jacr[:, arm.dof]])


def cartesian_wrench(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    arm: ArmIndex,
    x_d: FloatArray,
    quat_d: FloatArray,
    twist_d: FloatArray,
    gains: ImpedanceGains,
) -> FloatArray:
    """K (x_d - x) + D (twist_d - J q') at the handle, world frame, shape (6,) [N, Nm]."""
    jac = handle_jacobian(model, data, arm)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[arm.handle_site])
    error = np.concatenate([x_d - data.site_xpos[arm.handle_site], orientation_error(quat_d, quat)])
    twist = jac @ data.qvel[arm.dof]
    return np.asarray(gains.stiffness) * error + np.asarray(gains.damping) * (twist_d - twist)


def nullspace_torque(
    jac: FloatArray, q: FloatArray, qdot: FloatArray, q_rest: FloatArray, k_n: float
) -> FloatArray:
    """(I - J^T pinv(J^T)) (k_n (q_rest - q) - 2 sqrt(k_n) q'), shape (7,) [Nm]."""
    pinv_jt = np.linalg.solve(jac @ jac.T, jac)
    projector = np.eye(7) - jac.T @ pinv_jt
    return projector @ (k_n * (q_rest - q) - 2.0 * np.sqrt(k_n) * qdot)


class ImpedanceController:
    """Reference J^T impedance controller of one arm with rate and torque limits."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        arm: ArmIndex,
        gains: ImpedanceGains,
        nullspace_stiffness: float = 10.0,  # [Nm/rad]
        torque_rate_limit: float = 1000.0,  # [Nm/s]
    ) -> None:
        self.model, self.data, self.arm, self.gains = model, data, arm, gains
        self.k_n = nullspace_stiffness
        self.max_step = torque_rate_limit * float(model.opt.timestep)  # [Nm per step]
        self.q_rest = np.array(HOME_Q)
        self.previous: FloatArray | None = None

    def torque(self, x_d: FloatArray, quat_d: FloatArray, twist_d: FloatArray) -> FloatArray:
        """Joint torques (7,) [Nm] for the current state (call after mj_step1/mj_forward)."""
        m, d, arm = self.model, self.data, self.arm
        jac = handle_jacobian(m, d, arm)
        wrench = cartesian_wrench(m, d, arm, x_d, quat_d, twist_d, self.gains)
        tau = jac.T @ wrench + d.qfrc_bias[arm.dof]
        tau += nullspace_torque(jac, d.qpos[arm.qpos], d.qvel[arm.dof], self.q_rest, self.k_n)
        if self.previous is not None:
            tau = self.previous + np.clip(tau - self.previous, -self.max_step, self.max_step)
        tau = np.clip(tau, -TORQUE_LIMITS, TORQUE_LIMITS)
        self.previous = tau
        return tau
