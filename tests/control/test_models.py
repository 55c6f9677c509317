"""The authored MJCF: kinematics equal the published DH table, gravity compensation holds,
every model compiles and steps without warnings."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from control.dh import link_frames
from control.errors import ModelError
from control.scene import ArmIndex, load_scene, models_dir
from control.types import HOME_Q, SIDES

Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def _panda() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(models_dir() / "franka_panda" / "panda.xml"))
    return model, mujoco.MjData(model)


def test_forward_kinematics_matches_dh_table_over_random_poses() -> None:
    model, data = _panda()
    rng = np.random.default_rng(7)
    bodies = [model.body(f"link{i}").id for i in range(1, 8)]
    flange = model.site("flange").id
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(Q_MIN, Q_MAX)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        frames = link_frames(q)
        for body, frame in zip(bodies, frames[:7], strict=True):
            worst = max(worst, np.abs(data.xpos[body] - frame[:3, 3]).max())
            worst = max(worst, np.abs(data.xmat[body].reshape(3, 3) - frame[:3, :3]).max())
        worst = max(worst, np.abs(data.site_xpos[flange] - frames[7][:3, 3]).max())
        worst = max(worst, np.abs(data.site_xmat[flange].reshape(3, 3) - frames[7][:3, :3]).max())
    assert worst < 1e-9


def test_home_flange_sits_at_published_position() -> None:
    model, data = _panda()
    data.qpos[:] = HOME_Q
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(
        data.site_xpos[model.site("flange").id], (0.30702, 0.0, 0.59027), atol=1e-5
    )


def test_handle_frame_is_world_aligned_at_home_and_5cm_beyond_flange() -> None:
    model, data = _panda()
    data.qpos[:] = HOME_Q
    mujoco.mj_kinematics(model, data)
    handle, flange = model.site("handle").id, model.site("flange").id
    np.testing.assert_allclose(data.site_xmat[handle].reshape(3, 3), np.eye(3), atol=1e-3)
    gap = data.site_xpos[flange] - data.site_xpos[handle]
    np.testing.assert_allclose(gap, (0.0, 0.0, 0.05), atol=1e-4)


def test_gravity_compensation_holds_the_arm_still() -> None:
    model = load_scene()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for pose in [np.tile(HOME_Q, 2), np.tile(rng.uniform(Q_MIN + 0.2, Q_MAX - 0.2), 2)]:
        mujoco.mj_resetData(model, data)
        model.actuator_gainprm[:12, 0] = 0.0
        model.actuator_biasprm[:12, :3] = 0.0
        data.qpos[:] = pose
        for _ in range(2000):
            mujoco.mj_step1(model, data)
            data.ctrl[12:26] = data.qfrc_bias
            mujoco.mj_step2(model, data)
        assert np.abs(data.qpos - pose).max() < 1e-6


@pytest.mark.parametrize("path", ["franka_panda/panda.xml", "scene.xml"])
def test_every_model_compiles_and_steps_one_second_without_warnings(path: str) -> None:
    model = mujoco.MjModel.from_xml_path(str(models_dir() / path))
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    for _ in range(1000):
        mujoco.mj_step1(model, data)
        data.ctrl[-data.qfrc_bias.shape[0] :] = data.qfrc_bias
        mujoco.mj_step2(model, data)
    assert all(int(w.number) == 0 for w in data.warning), [w.number for w in data.warning]
    assert np.all(np.isfinite(data.qpos))


def test_scene_has_both_arms_with_their_prefixes_and_bases() -> None:
    model = load_scene()
    arms = {side: ArmIndex.from_model(model, side) for side in SIDES}
    np.testing.assert_allclose(arms["patient"].base, (0.0, -0.6, 0.0))
    np.testing.assert_allclose(arms["therapist"].base, (0.0, 0.6, 0.0))
    assert model.nu == 26
    assert model.nv == 14
    assert float(model.opt.timestep) == 0.001


def test_published_torque_limits_are_the_motor_ranges() -> None:
    model = load_scene()
    arm = ArmIndex.from_model(model, "patient")
    ranges = model.actuator_ctrlrange[arm.motors]
    np.testing.assert_array_equal(ranges[:, 1], [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(model.jnt_actfrcrange[:7, 1], [87, 87, 87, 87, 12, 12, 12])


def test_scene_xml_carries_the_impedance_gains_in_the_form_control_writes() -> None:
    from control.config import PATIENT_GAINS, THERAPIST_GAINS
    from control.scene import set_impedance_gains

    model = load_scene()
    written = load_scene()
    for side, gains in zip(SIDES, (PATIENT_GAINS, THERAPIST_GAINS), strict=True):
        set_impedance_gains(written, ArmIndex.from_model(written, side), gains)
    imp = np.flatnonzero(model.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE)
    assert len(imp) == 12
    np.testing.assert_array_equal(model.actuator_gainprm[imp, 0], 1.0)
    np.testing.assert_array_equal(model.actuator_gainprm[imp], written.actuator_gainprm[imp])
    np.testing.assert_array_equal(model.actuator_biasprm[imp], written.actuator_biasprm[imp])


@pytest.mark.parametrize("side", SIDES)
def test_the_home_keyframe_of_scene_xml_is_home_q_for_each_arm(side: str) -> None:
    """The home pose is defined once (``control.types.HOME_Q``); the scene file's ``home``
    keyframe, read as authored (nothing written at run time), must hold the same angles."""
    model = mujoco.MjModel.from_xml_path(str(models_dir() / "scene.xml"))
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    assert key >= 0, "scene.xml has no 'home' keyframe"
    arm = ArmIndex.from_model(model, side)
    assert tuple(model.key_qpos[key, arm.qpos]) == HOME_Q


def _trajectory(model: mujoco.MjModel, steps: int, seed: int) -> np.ndarray:
    """qpos and qvel after each of ``steps`` steps from home under seeded random controls."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    controls = np.random.default_rng(seed).normal(scale=2.0, size=(steps, model.nu))
    states = np.empty((steps, model.nq + model.nv))
    for k in range(steps):
        data.ctrl[:] = controls[k]
        mujoco.mj_step(model, data)
        states[k, : model.nq], states[k, model.nq :] = data.qpos, data.qvel
    return states


def test_the_physics_scene_drops_the_visual_geoms_and_keeps_the_dynamics_bit_for_bit() -> None:
    visual, physics = load_scene(), load_scene(visual=False)
    assert visual.ngeom > 0
    assert physics.ngeom == 0
    assert (physics.nbody, physics.nsite, physics.nu) == (visual.nbody, visual.nsite, visual.nu)
    for name in ("body_mass", "body_inertia", "body_ipos", "dof_frictionloss"):
        assert np.array_equal(getattr(physics, name), getattr(visual, name)), name
    assert np.array_equal(_trajectory(physics, 2000, 3), _trajectory(visual, 2000, 3))


def _scene_with_geom(tmp_path: Path, geom: str) -> Path:
    """A copy of scene.xml whose floor is replaced by ``geom`` (franka_panda/ linked in)."""
    (tmp_path / "franka_panda").symlink_to(models_dir() / "franka_panda")
    text = (models_dir() / "scene.xml").read_text()
    floor = next(line for line in text.splitlines() if '<geom name="floor"' in line)
    target = tmp_path / "scene.xml"
    target.write_text(text.replace(floor, geom))
    return target


@pytest.mark.parametrize(
    ("geom", "reason"),
    [
        ('<geom name="box" type="box" size="0.1 0.1 0.1" pos="1 0 0"/>', "can collide"),
        (
            '<body pos="1 0 0"><geom type="sphere" size="0.1" contype="0" conaffinity="0"/></body>',
            "carry mass",
        ),
        (
            '<body pos="1 0 0"><joint type="free"/><geom type="sphere" size="0.1" '
            'contype="0" conaffinity="0"/></body>',
            "carry mass",
        ),
    ],
)
def test_a_scene_whose_geoms_collide_or_carry_mass_has_no_physics_only_model(
    tmp_path: Path, geom: str, reason: str
) -> None:
    path = _scene_with_geom(tmp_path, geom)
    assert load_scene(path=path).ngeom > 0  # the visual model is fine
    with pytest.raises(ModelError, match=reason):
        load_scene(path=path, visual=False)
