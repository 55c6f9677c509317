"""Both Panda arms as viser nodes, built once from :class:`control.geometry.SceneGeometry`.

One frame per *body* (``/robot/<body name>``) carries that body's geoms as static children
(their body-frame poses are set once). Each published frame only moves the body frames.
Capsules (the Panda's collision-style visuals) become small numpy meshes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from control.geometry import GeomShape, SceneGeometry
from control.types import FloatArray

ROOT = "/robot"
SIDE_TINT = {"patient": (235, 150, 80), "therapist": (80, 140, 225)}  # RGB per arm


def body_node(body_name: str) -> str:
    """Scene-node name of a body's frame, e.g. ``/robot/patient/link3``."""
    return f"{ROOT}/{body_name}"


def capsule_mesh(
    radius: float, half_length: float, segments: int = 16, rings: int = 4
) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """A capsule along +z (MuJoCo's convention): cylinder of ``2 * half_length`` plus caps."""
    phi = np.linspace(0.0, np.pi / 2, rings + 1)
    top = [(np.sin(p) * radius, half_length + np.cos(p) * radius) for p in phi]
    profile = top + [(r, -z) for r, z in reversed(top)]  # (ring radius, z), top to bottom
    theta = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    verts = [(r * np.cos(t), r * np.sin(t), z) for r, z in profile for t in theta]  # row k = ring k
    faces = []
    for k in range(len(profile) - 1):
        for j in range(segments):
            a, b = k * segments + j, k * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, c, b), (b, c, d)]
    return np.asarray(verts, np.float32), np.asarray(faces, np.uint32)


def _color(geom: GeomShape, side: str) -> tuple[int, int, int]:
    """The geom's colour blended half-way toward its arm's tint (arms readable at a glance)."""
    tint = SIDE_TINT.get(side, (180, 180, 180))
    rgb = [int(0.5 * 255 * c + 0.5 * t) for c, t in zip(geom.rgba[:3], tint, strict=True)]
    return (rgb[0], rgb[1], rgb[2])


def add_geom(scene: Any, name: str, geom: GeomShape, side: str) -> Any:
    """One static geom under its body frame (pose in the body frame)."""
    color = _color(geom, side)
    opacity = geom.rgba[3] if geom.rgba[3] < 0.999 else None
    pose = {"position": geom.pos, "wxyz": geom.quat}
    r, a, b = geom.size
    if geom.kind == "sphere":
        return scene.add_icosphere(name, radius=r, color=color, opacity=opacity, **pose)
    if geom.kind == "box":
        return scene.add_box(name, color=color, dimensions=(2 * r, 2 * a, 2 * b), **pose)
    if geom.kind == "cylinder":
        return scene.add_cylinder(name, radius=r, height=2 * a, color=color, **pose)
    if geom.kind == "ellipsoid":
        return scene.add_icosphere(name, radius=1.0, scale=(r, a, b), color=color, **pose)
    if geom.kind == "capsule":
        vertices, faces = capsule_mesh(r, a)
        return scene.add_mesh_simple(name, vertices, faces, color=color, opacity=opacity, **pose)
    raise ValueError(
        f"geom {geom.name!r} has kind {geom.kind!r}; "
        "known: sphere, box, cylinder, ellipsoid, capsule"
    )


def add_robot(scene: Any, geometry: SceneGeometry) -> list[Any]:
    """Add every body frame with its geoms; returns the frames in ``body_poses`` row order.

    The frames start hidden (there is no pose before the first live frame);
    :func:`move_bodies` shows them.
    """
    frames = []
    for body in geometry.bodies:
        side = body.name.split("/", 1)[0]
        frame = scene.add_frame(body_node(body.name), show_axes=False, visible=False)
        for k, geom in enumerate(body.geoms):
            add_geom(scene, f"{body_node(body.name)}/g{k}", geom, side)
        frames.append(frame)
    return frames


def move_bodies(frames: list[Any], poses: FloatArray) -> None:
    """Set each body frame's world pose from a ``body_poses`` row (x y z qw qx qy qz)."""
    if len(poses) != len(frames):
        raise ValueError(
            f"got {len(poses)} body poses for {len(frames)} bodies; the LiveFrame must come "
            "from the same scene as the SceneGeometry"
        )
    for frame, row in zip(frames, poses, strict=True):
        frame.position = row[:3]
        frame.wxyz = row[3:]
        frame.visible = True  # a no-op message-wise once shown
