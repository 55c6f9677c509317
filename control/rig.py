"""The rig: one MuJoCo model/data pair of the two-Panda scene with everything resolved from it
once (both arms' ids, the handle Jacobian cache, the time step), and the start state episodes
are restored from.

A :class:`Rig` is frozen: its fields never change, only the MjData it holds is stepped (by the
1 kHz loop, its single owner). A :class:`StartState` is a read-only copy of that MjData's
state plus the momentum-observer residual that belongs to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from control.config import PlantConfig
from control.observer import JacobianCache
from control.rowcopy import LogBuffers
from control.scene import ArmIndex, load_scene
from control.types import FloatArray


@dataclass(frozen=True)
class Rig:
    """The scene's model and data, the ids of both arms, their Jacobian cache and dt."""

    model: mujoco.MjModel
    data: mujoco.MjData
    patient: ArmIndex
    therapist: ArmIndex
    jacobians: JacobianCache  # handle J, pinv(J^T) and null-space projector of both arms
    dt: float  # control and integration step [s] (models/scene.xml: 0.001)
    logs: LogBuffers = field(default_factory=LogBuffers, compare=False)  # runs' per-step logs

    @classmethod
    def load(cls, plant: PlantConfig) -> Rig:
        """Compile the scene's physics (no visual geoms) with ``plant``'s joint parameters and
        resolve every id once."""
        model = load_scene(plant, visual=False)
        data = mujoco.MjData(model)
        patient = ArmIndex.from_model(model, "patient")
        therapist = ArmIndex.from_model(model, "therapist")
        jacobians = JacobianCache(model, data, [patient, therapist])
        return cls(model, data, patient, therapist, jacobians, float(model.opt.timestep))

    def patient_handle_xy(self) -> FloatArray:
        """Patient handle position in the patient base frame, planar (2,) [m]."""
        arm = self.patient
        return np.asarray(self.data.site_xpos[arm.handle_site][:2] - arm.base[:2])


@dataclass(frozen=True)
class StartState:
    """A snapshot of the rig to begin episodes from (read-only arrays)."""

    qpos: FloatArray  # (nq,) joint positions [rad]
    qvel: FloatArray  # (nv,) joint velocities [rad/s]
    qacc_warmstart: FloatArray  # (nv,) constraint-solver warm start [rad/s^2]
    mocap_pos: FloatArray  # (2, 3) controller set-points, world frame [m]
    mocap_quat: FloatArray  # (2, 4) set-point orientations (w, x, y, z)
    residual: FloatArray  # (nv,) momentum-observer residual r at this state [Nm]

    @classmethod
    def capture(cls, rig: Rig, residual: FloatArray) -> StartState:
        """Copy ``rig``'s current state and the observer residual that goes with it."""
        d = rig.data
        arrays = (d.qpos, d.qvel, d.qacc_warmstart, d.mocap_pos, d.mocap_quat, residual)
        return cls(*(_frozen_copy(a) for a in arrays))

    def restore(self, rig: Rig) -> None:
        """Reset ``rig``'s data to this state (time 0, forces cleared) and recompute it."""
        d = rig.data
        mujoco.mj_resetData(rig.model, d)
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = self.qpos, self.qvel, self.qacc_warmstart
        d.mocap_pos[:], d.mocap_quat[:] = self.mocap_pos, self.mocap_quat
        mujoco.mj_forward(rig.model, d)


def _frozen_copy(array: FloatArray) -> FloatArray:
    out = np.array(array, dtype=np.float64)
    out.flags.writeable = False
    return out
