"""Static scene geometry as plain data, for the browser views (no mujoco: web/ imports it).

:func:`control.scene.scene_geometry` fills these types from a compiled MuJoCo model and
:func:`control.scene.body_poses` gives the live poses of the same bodies. Poses are in the
world frame [m]; quaternions are (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass

GEOM_TYPES = {0: "plane", 2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box"}


@dataclass(frozen=True)
class GeomShape:
    """One visual primitive fixed to a body.

    kind: plane | sphere | capsule | ellipsoid | cylinder | box; size: MuJoCo's size triple
    (radius / half-lengths) [m]; pos, quat: pose in the body frame; rgba in [0, 1].
    """

    name: str
    kind: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class BodyShape:
    """A body of the scene and its geoms; ``index`` is its row in ``body_poses``."""

    name: str
    index: int
    geoms: tuple[GeomShape, ...]


@dataclass(frozen=True)
class SceneGeometry:
    """The moving bodies with visual geoms, plus the arms' base positions [m] (world)."""

    bodies: tuple[BodyShape, ...]
    patient_base: tuple[float, float, float]
    therapist_base: tuple[float, float, float]
    task_height: float  # handle height of the task plane in the base frame [m]
    body_ids: tuple[int, ...]  # MuJoCo ids, in row order of body_poses
