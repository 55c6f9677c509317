"""Polylines for the 3D views as plain numpy: task-plane points to world points, line
segments (solid or dotted), decimation, the GMR variance band as a triangle strip, and the
bounded path history of the running and previous episodes.

Task coordinates are planar, in an arm's base frame [m]; the task plane lies ``height`` [m]
above the base. World = base + (x, y, height) (the bases are not rotated).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from control.types import FloatArray

Vec3 = tuple[float, float, float]
EMPTY_SEGMENTS = np.zeros((1, 2, 3), dtype=np.float32)  # viser needs >= 1 segment


def to_world(xy: FloatArray, base: Vec3, height: float, lift: float = 0.0) -> FloatArray:
    """Planar task points, shape (N, 2), to world points (N, 3) [m]; ``lift`` raises them."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    out = np.empty((len(xy), 3))
    out[:, 0] = xy[:, 0] + base[0]
    out[:, 1] = xy[:, 1] + base[1]
    out[:, 2] = base[2] + height + lift
    return out


def segments(points: FloatArray, closed: bool = False) -> NDArray[np.float32]:
    """Consecutive points as line segments, shape (N-1, 2, 3) (one zero segment if N < 2)."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if closed and len(pts) > 2:
        pts = np.vstack([pts, pts[:1]])
    if len(pts) < 2:
        return EMPTY_SEGMENTS.copy()
    return np.stack([pts[:-1], pts[1:]], axis=1)


def dotted(points: FloatArray, dash: float = 0.012) -> NDArray[np.float32]:
    """A dotted polyline: dashes of length ``dash`` [m] with equal gaps, along the path."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 2:
        return EMPTY_SEGMENTS.copy()
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if arc[-1] <= dash:
        return segments(pts)
    starts = np.arange(0.0, arc[-1] - dash / 2, 2 * dash)
    ends = np.minimum(starts + dash, arc[-1])
    a = np.column_stack([np.interp(starts, arc, pts[:, k]) for k in range(3)])
    b = np.column_stack([np.interp(ends, arc, pts[:, k]) for k in range(3)])
    return np.stack([a, b], axis=1).astype(np.float32)


def decimate(points: FloatArray, max_points: int) -> FloatArray:
    """At most ``max_points`` rows of ``points``, evenly spaced, first and last kept."""
    pts = np.asarray(points)
    if len(pts) <= max_points:
        return pts
    idx = np.unique(np.linspace(0, len(pts) - 1, max_points).round().astype(int))
    return pts[idx]


def band_mesh(
    mean: FloatArray, sd: FloatArray, base: Vec3, height: float, k: float = 2.0
) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """The variance band around a planar path as a triangle strip (vertices, faces).

    mean (N, 2) [m] and sd (N, 2) [m] per axis; the half-width at each point is ``k`` SD
    measured along the path normal. Returns vertices (2N, 3) and faces (2(N-1), 3).
    """
    mean = np.asarray(mean, dtype=np.float64).reshape(-1, 2)
    sd = np.asarray(sd, dtype=np.float64).reshape(-1, 2)
    if len(mean) < 2:
        return np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32)
    tangent = np.gradient(mean, axis=0)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.divide(tangent, norm, out=np.zeros_like(tangent), where=norm > 1e-12)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    half = k * np.sqrt((sd[:, 0] * normal[:, 0]) ** 2 + (sd[:, 1] * normal[:, 1]) ** 2)
    left = to_world(mean + normal * half[:, None], base, height, -0.001)
    right = to_world(mean - normal * half[:, None], base, height, -0.001)
    vertices = np.empty((2 * len(mean), 3), dtype=np.float32)
    vertices[0::2], vertices[1::2] = left, right
    i = np.arange(len(mean) - 1, dtype=np.uint32) * 2
    faces = np.concatenate(
        [np.column_stack([i, i + 1, i + 2]), np.column_stack([i + 1, i + 3, i + 2])]
    )
    return vertices, faces.astype(np.uint32)


class PathHistory:
    """The running episode's path plus the last ``keep`` finished ones (bounded, decimated).

    ``add`` appends a planar point of episode (iteration, episode); a new key finishes the
    previous path. The running path never holds more than ``max_points`` points: when full,
    every other point is dropped and the sampling stride doubles.
    """

    def __init__(self, keep: int = 5, max_points: int = 200, finished_points: int = 100) -> None:
        self.keep = keep
        self.max_points = max_points
        self.finished_points = finished_points
        self.previous: deque[FloatArray] = deque(maxlen=keep)
        self._key: tuple[int, int] | None = None
        self._points: list[tuple[float, float]] = []
        self._stride = 1
        self._seen = 0
        self.version = 0  # bumps when ``previous`` changes

    def add(self, key: tuple[int, int], xy: Sequence[float]) -> None:
        """Record the point ``xy`` [m] of episode ``key`` = (iteration, episode)."""
        if key != self._key:
            self.finish()
            self._key = key
        self._seen += 1
        if (self._seen - 1) % self._stride:
            return
        self._points.append((float(xy[0]), float(xy[1])))
        if len(self._points) > self.max_points:
            self._points = self._points[::2]
            self._stride *= 2

    def finish(self) -> None:
        """Close the running path (it joins the previous ones if it has >= 2 points)."""
        if len(self._points) >= 2:
            self.previous.append(decimate(np.asarray(self._points), self.finished_points))
            self.version += 1
        self._points, self._stride, self._seen = [], 1, 0

    @property
    def current(self) -> FloatArray:
        """The running path, shape (M, 2) [m]."""
        return np.asarray(self._points, dtype=np.float64).reshape(-1, 2)


def many_segments(paths: Sequence[FloatArray], base: Vec3, height: float) -> NDArray[np.float32]:
    """Several planar paths as one set of line segments (no segment joins two paths)."""
    parts = [segments(to_world(p, base, height)) for p in paths if len(p) >= 2]
    return np.concatenate(parts) if parts else EMPTY_SEGMENTS.copy()
