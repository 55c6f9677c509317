"""The Cartesian impedance law: compiled (MuJoCo site actuators) equals the Python J^T law,
orientation errors are sign-safe and take the shortest path, zero error gives zero force."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.config import PATIENT_GAINS, THERAPIST_GAINS, ImpedanceGains
from control.impedance import (
    ImpedanceController,
    cartesian_wrench,
    handle_jacobian,
    orientation_error,
)
from control.scene import ArmIndex, load_scene, reset_home, set_impedance_gains
from control.types import HOME_Q, Side


def _random_state(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
    reset_home(model, data)
    data.qpos[:14] += rng.normal(0.0, 0.01, 14)
    data.qvel[:14] = rng.normal(0.0, 0.05, 14)
    for mocap in range(2):
        data.mocap_pos[mocap] += rng.normal(0.0, 0.005, 3)
        q = rng.normal(size=4)
        data.mocap_quat[mocap] = np.array([1.0, 0, 0, 0]) + 0.02 * q
        data.mocap_quat[mocap] /= np.linalg.norm(data.mocap_quat[mocap])


@pytest.mark.parametrize(
    ("side", "gains", "rotated_target"),
    [("patient", PATIENT_GAINS, False), ("therapist", THERAPIST_GAINS, True)],
)
def test_site_actuators_apply_exactly_the_jt_impedance_law(
    side: Side, gains: ImpedanceGains, rotated_target: bool
) -> None:
    """Patient targets keep the world orientation (K_z differs from K_xy); the therapist's
    target turns with the patient handle, which is exact because its gains are isotropic."""
    model = load_scene()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    arm = ArmIndex.from_model(model, side)
    set_impedance_gains(model, arm, gains)
    other = ArmIndex.from_model(model, "therapist" if side == "patient" else "patient")
    model.actuator_gainprm[other.impedance, 0] = 0.0
    model.actuator_biasprm[other.impedance, :3] = 0.0
    for _ in range(20):
        _random_state(model, data, rng)
        if not rotated_target:
            data.mocap_quat[arm.mocap] = (1.0, 0.0, 0.0, 0.0)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, data.mocap_quat[arm.mocap])
        to_target = mat.reshape(3, 3).T
        twist_d = rng.normal(0.0, 0.05, 6)
        local = np.concatenate([to_target @ twist_d[:3], to_target @ twist_d[3:]])
        data.ctrl[:] = 0.0
        data.ctrl[arm.impedance] = np.asarray(gains.damping) * local
        mujoco.mj_forward(model, data)
        wrench = cartesian_wrench(
            model, data, arm, data.mocap_pos[arm.mocap], data.mocap_quat[arm.mocap], twist_d, gains
        )
        expected = handle_jacobian(model, data, arm).T @ wrench
        assert np.all(np.abs(expected) < [87, 87, 87, 87, 12, 12, 12])  # no clamping involved
        np.testing.assert_allclose(data.qfrc_actuator[arm.dof], expected, atol=1e-9)


def test_impedance_force_is_zero_at_the_target_with_zero_velocity() -> None:
    model = load_scene()
    data = mujoco.MjData(model)
    reset_home(model, data)
    arm = ArmIndex.from_model(model, "patient")
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[arm.handle_site])
    wrench = cartesian_wrench(
        model, data, arm, data.site_xpos[arm.handle_site].copy(), quat, np.zeros(6), PATIENT_GAINS
    )
    np.testing.assert_allclose(wrench, 0.0, atol=1e-12)


def test_orientation_error_is_the_same_for_q_and_minus_q() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        a, b = rng.normal(size=4), rng.normal(size=4)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        np.testing.assert_allclose(orientation_error(a, b), orientation_error(-a, b), atol=1e-12)


def test_orientation_error_takes_the_shortest_path() -> None:
    angle = 3.3  # [rad] about z, > pi: the short way round is 3.3 - 2 pi = -2.983
    target = np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])
    err = orientation_error(target, np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(err, (0.0, 0.0, angle - 2 * np.pi), atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_orientation_error_recovers_small_and_large_rotations(
    angle: float, x: float, y: float, z: float
) -> None:
    axis = np.array([x, y, z])
    if np.linalg.norm(axis) < 1e-3:
        return
    axis /= np.linalg.norm(axis)
    target = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    np.testing.assert_allclose(
        orientation_error(target, np.array([1.0, 0, 0, 0])), angle * axis, atol=1e-9
    )


def test_reference_controller_limits_torque_rate_and_magnitude() -> None:
    model = load_scene()
    data = mujoco.MjData(model)
    reset_home(model, data)
    arm = ArmIndex.from_model(model, "patient")
    ctrl = ImpedanceController(model, data, arm, PATIENT_GAINS, torque_rate_limit=1000.0)
    x_d = data.site_xpos[arm.handle_site].copy()
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    first = ctrl.torque(x_d, quat, np.zeros(6))
    jumped = ctrl.torque(x_d + np.array([0.3, 0.0, 0.0]), quat, np.zeros(6))  # 60 N step
    assert np.abs(jumped - first).max() <= 1.0 + 1e-12  # 1 Nm per 1 ms step
    assert np.all(np.abs(jumped) <= [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(HOME_Q, data.qpos[:7])
