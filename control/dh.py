"""Forward kinematics of the Panda from Franka's modified (Craig) DH table, in numpy.

T_i = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(q_i) TransZ(d_i); the flange adds d = 0.107 m.
Independent of MuJoCo: the tests check the MJCF against it.
"""

from __future__ import annotations

import numpy as np

from control.types import FloatArray

#: (a_{i-1} [m], d_i [m], alpha_{i-1} [rad]) for joints 1..7 and the flange (theta = 0).
DH_TABLE: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
)
FLANGE_D = 0.107  # [m]


def dh_transform(a: float, d: float, alpha: float, theta: float) -> FloatArray:
    """Homogeneous transform (4, 4) of one modified-DH link."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -d * sa],
            [st * sa, ct * sa, ca, d * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def link_frames(q: FloatArray) -> list[FloatArray]:
    """Base-frame transforms of links 1..7 and the flange for joint angles ``q`` (7,) [rad]."""
    frames, pose = [], np.eye(4)
    for (a, d, alpha), theta in zip(DH_TABLE, q, strict=True):
        pose = pose @ dh_transform(a, d, alpha, float(theta))
        frames.append(pose)
    frames.append(pose @ dh_transform(0.0, FLANGE_D, 0.0, 0.0))
    return frames
