"""Pure data types exchanged with the rest of the system (no mujoco import).

:class:`PlanarTrajectory` is what the patient-side controller tracks (a reference x_r);
:class:`EpisodeRecord` is one episode's 1 kHz record: equally long arrays, positions in the
arm's own base frame. The same container is stored, exported (CSV/NPZ) and fed to policy/.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlanarTrajectory:
    """A planar trajectory sampled on a uniform time grid.

    t: shape (T,) [s]; position: shape (T, 2) [m] (base frame); velocity: shape (T, 2) [m/s].
    """

    t: FloatArray
    position: FloatArray
    velocity: FloatArray

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in ("position", "velocity"):
            arr = getattr(self, name)
            if arr.shape != (n, 2):
                raise ValueError(f"{name} must have shape ({n}, 2) to match t, got {arr.shape}")


#: Units of every array field of EpisodeRecord, used by exports and docs.
RECORD_UNITS: dict[str, str] = {
    "t": "s",
    "x_e": "m",
    "x_r": "m",
    "xd_r": "m/s",
    "patient_pos": "m",
    "patient_vel": "m/s",
    "therapist_pos": "m",
    "therapist_vel": "m/s",
    "corrective_force": "N",
    "patient_force": "N",
    "band_force": "N",
    "therapist_force": "N",
    "f_ext_therapist": "N",
    "f_ext_therapist_true": "N",
    "f_ext_patient": "N",
    "f_ext_patient_true": "N",
    "stiffness": "N/m",
    "q_patient": "rad",
    "q_therapist": "rad",
}


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode at 1 kHz. All arrays have T rows; positions are in each arm's base frame.

    Fields (units in :data:`RECORD_UNITS`):
      t (T,); x_e, x_r, xd_r (T, 2): desired motion, reference and its velocity;
      patient_pos/vel, therapist_pos/vel (T, 3): handle positions and velocities;
      corrective_force (T, 2): planar force the patient-side robot applies (the impedance
        force; for baseline 2 the transmitted therapist force);
      patient_force (T, 2): the patient's own force (intent, noise, tremor, spasticity or
        the browser human); band_force (T, 2); therapist_force (T, 2): the therapist's force
        on the therapist handle (simulated or browser);
      f_ext_therapist / f_ext_patient (T, 3): momentum-observer estimates at the handles;
      f_ext_*_true (T, 3): the forces actually applied (ground truth, simulation only);
      stiffness (T,): patient-side planar stiffness in use; q_patient, q_therapist (T, 7).
    ``meta`` holds method, stage, seed, task, counters (overruns, interventions), etc.
    """

    t: FloatArray
    x_e: FloatArray
    x_r: FloatArray
    xd_r: FloatArray
    patient_pos: FloatArray
    patient_vel: FloatArray
    therapist_pos: FloatArray
    therapist_vel: FloatArray
    corrective_force: FloatArray
    patient_force: FloatArray
    band_force: FloatArray
    therapist_force: FloatArray
    f_ext_therapist: FloatArray
    f_ext_therapist_true: FloatArray
    f_ext_patient: FloatArray
    f_ext_patient_true: FloatArray
    stiffness: FloatArray
    q_patient: FloatArray
    q_therapist: FloatArray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in array_fields():
            arr = getattr(self, name)
            if arr.shape[0] != n:
                raise ValueError(f"{name} has {arr.shape[0]} rows; every field needs {n}")

    @property
    def n_samples(self) -> int:
        """Number of 1 kHz samples T."""
        return len(self.t)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    def arrays(self) -> dict[str, FloatArray]:
        """Every array field by name (for storage and export)."""
        return {name: getattr(self, name) for name in array_fields()}

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, FloatArray], meta: dict[str, Any] | None = None
    ) -> EpisodeRecord:
        """Rebuild a record from :meth:`arrays` output; missing fields raise a KeyError."""
        return cls(**{name: np.asarray(arrays[name]) for name in array_fields()}, meta=meta or {})

    def to_policy(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t, patient planar positions, estimated therapist planar force) for policy/."""
        return self.t, self.patient_pos[:, :2], self.f_ext_therapist[:, :2]


def array_fields() -> list[str]:
    """Names of the array fields of :class:`EpisodeRecord`, in declaration order."""
    return [f.name for f in fields(EpisodeRecord) if f.name != "meta"]
