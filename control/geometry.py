"""Static scene geometry and live body poses as plain arrays, for the browser views.

The data types are pure (numpy only). :func:`scene_geometry` and :func:`body_poses` need a
MuJoCo model/data and import mujoco lazily, so ``import control.geometry`` stays free of
mujoco for web/. Poses are in the world frame [m]; quaternions are (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import mujoco

FloatArray = NDArray[np.float64]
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
    """A body of the scene and its geoms; ``index`` is its row in :func:`body_poses`."""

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


def scene_geometry(model: mujoco.MjModel) -> SceneGeometry:
    """Export the visual geometry of every body that carries geoms (floor excluded)."""
    from control.scene import ArmIndex
    from control.tasks import TASK_HEIGHT

    bodies: list[BodyShape] = []
    ids: list[int] = []
    for body in range(1, model.nbody):
        found = (_geom(model, g) for g in range(model.ngeom) if model.geom_bodyid[g] == body)
        geoms = tuple(g for g in found if g is not None)
        if geoms:
            bodies.append(BodyShape(_name(model, body), len(ids), geoms))
            ids.append(body)
    base = {s: ArmIndex.from_model(model, s).base for s in ("patient", "therapist")}
    return SceneGeometry(
        bodies=tuple(bodies),
        patient_base=_t3(base["patient"]),
        therapist_base=_t3(base["therapist"]),
        task_height=TASK_HEIGHT,
        body_ids=tuple(ids),
    )


def body_poses(
    data: mujoco.MjData, body_ids: tuple[int, ...], out: FloatArray | None = None
) -> FloatArray:
    """World poses of ``body_ids`` as rows (x, y, z, qw, qx, qy, qz), shape (B, 7)."""
    idx = np.asarray(body_ids)
    out = np.empty((len(idx), 7)) if out is None else out
    out[:, :3] = data.xpos[idx]
    out[:, 3:] = data.xquat[idx]
    return out


def _geom(model: Any, g: int) -> GeomShape | None:
    kind = GEOM_TYPES.get(int(model.geom_type[g]))
    if kind is None or kind == "plane":
        return None
    return GeomShape(
        name=_geom_name(model, g),
        kind=kind,
        size=_t3(model.geom_size[g]),
        pos=_t3(model.geom_pos[g]),
        quat=tuple(float(v) for v in model.geom_quat[g]),  # type: ignore[arg-type]
        rgba=tuple(float(v) for v in model.geom_rgba[g]),  # type: ignore[arg-type]
    )


def _name(model: Any, body: int) -> str:
    return str(model.body(body).name) or f"body{body}"


def _geom_name(model: Any, g: int) -> str:
    return str(model.geom(g).name) or f"geom{g}"


def _t3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
