"""Desired motions x_e: closed polygons in the base X-Y plane, minimum-jerk per side.

Pure numpy (no mujoco), so web/ and server/ can use it. Positions are in the arm's base
frame [m], time in seconds from the start of the episode.

Each side is a minimum-jerk segment s(u) = 10u^3 - 15u^4 + 6u^5 that starts and stops at
rest, so the motion stops at every corner (the paper's tasks are point-to-point strokes).
Side durations are proportional to side length, so every side has the same peak speed
1.875 L / T_side. Key points are the corners after the start (B, C for the triangle; B, C,
D for the rectangle); the closing corner is the start/end point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from control.errors import ConfigError
from control.types import FloatArray

#: Planar workspace of the handle in the base frame where tasks may lie [m].
TASK_X_RANGE: tuple[float, float] = (0.25, 0.75)
TASK_Y_RANGE: tuple[float, float] = (-0.35, 0.35)
TASK_HEIGHT: float = 0.40  # handle height of the task plane [m] (flange at 0.45 m)
DURATION_RANGE: tuple[float, float] = (4.0, 60.0)  # [s]
MAX_PEAK_SPEED: float = 0.5  # [m/s]
MIN_SIDE: float = 0.02  # shortest side of a task polygon [m]

TRIANGLE = ((0.40, -0.15), (0.65, 0.0), (0.40, 0.15))
RECTANGLE = ((0.40, -0.15), (0.60, -0.15), (0.60, 0.15), (0.40, 0.15))
NAMED_TASKS: dict[str, tuple[tuple[float, float], ...]] = {
    "triangle": TRIANGLE,
    "rectangle": RECTANGLE,
}


@dataclass(frozen=True)
class DesiredMotion:
    """A closed polygon traversed once in ``duration`` seconds, stopping at every corner.

    Attributes
    ----------
    corners : shape (C, 2), the polygon's corners in order [m]; the motion returns to
        ``corners[0]``.
    duration : total time ΔT [s].
    name : label used in records and plots.
    """

    corners: FloatArray
    duration: float = 10.0
    name: str = "polygon"
    height: float = TASK_HEIGHT
    _bounds: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        corners = _validated_corners(self.corners)
        object.__setattr__(self, "corners", corners)
        _validate_duration(self.duration)
        lengths = np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1)
        times = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum() * self.duration])
        object.__setattr__(self, "_bounds", times)
        peak = 1.875 * float(lengths.max() / np.diff(times).max())
        if peak > MAX_PEAK_SPEED:
            raise ConfigError(
                f"duration = {self.duration} s gives a peak speed of {peak:.2f} m/s "
                f"> {MAX_PEAK_SPEED} m/s; use a longer duration"
            )

    @property
    def corner_times(self) -> FloatArray:
        """Arrival time at each corner including the return to the start, shape (C+1,) [s]."""
        return self._bounds.copy()

    @property
    def key_points(self) -> FloatArray:
        """Corners after the start, shape (K, 2) [m] (K = C - 1)."""
        return self.corners[1:].copy()

    @property
    def key_times(self) -> FloatArray:
        """Arrival times at the key points, shape (K,) [s]."""
        return self._bounds[1:-1].copy()

    @property
    def centroid(self) -> FloatArray:
        """Mean of the corners, shape (2,) [m]."""
        return self.corners.mean(axis=0)

    @property
    def peak_speed(self) -> float:
        """Largest speed along the motion [m/s]."""
        lengths = np.linalg.norm(
            np.diff(np.vstack([self.corners, self.corners[:1]]), axis=0), axis=1
        )
        return float(1.875 * (lengths / np.diff(self._bounds)).max())

    def sample(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and acceleration at times ``t``.

        Parameters
        ----------
        t : shape (T,), times [s]; values outside [0, duration] are clamped (rest).

        Returns
        -------
        position (T, 2) [m], velocity (T, 2) [m/s], acceleration (T, 2) [m/s^2].
        """
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        side = np.clip(np.searchsorted(self._bounds, t, side="right") - 1, 0, len(self.corners) - 1)
        t0, t1 = self._bounds[side], self._bounds[side + 1]
        u = (t - t0) / (t1 - t0)
        s, ds, dds = _min_jerk(u)
        start = self.corners[side]
        delta = np.vstack([self.corners[1:], self.corners[:1]])[side] - start
        span = (t1 - t0)[:, None]
        return (
            start + s[:, None] * delta,
            ds[:, None] * delta / span,
            dds[:, None] * delta / span**2,
        )

    def time_grid(self, dt: float = 0.001) -> FloatArray:
        """Sample times 0, dt, ..., duration, shape (round(duration/dt) + 1,) [s]."""
        n = int(round(self.duration / dt))
        return np.arange(n + 1, dtype=np.float64) * dt


def _min_jerk(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Minimum-jerk profile s(u) and its first two derivatives in u, for u in [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = 30 * u**2 * (1 - u) ** 2
    dds = 60 * u * (1 - u) * (1 - 2 * u)
    return s, ds, dds


def _validated_corners(corners: object) -> FloatArray:
    try:
        arr = np.asarray(corners, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"corners must be a list of [x, y] pairs in metres: {exc}") from exc
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
        raise ConfigError(f"corners must have shape (C >= 3, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError("corners must be finite numbers (no NaN or inf)")
    _check_inside(arr)
    sides = np.linalg.norm(np.diff(np.vstack([arr, arr[:1]]), axis=0), axis=1)
    if sides.min() < MIN_SIDE:
        raise ConfigError(
            f"every side must be at least {MIN_SIDE} m long; shortest is {sides.min():.4f} m"
        )
    return arr


def _check_inside(arr: FloatArray) -> None:
    (xlo, xhi), (ylo, yhi) = TASK_X_RANGE, TASK_Y_RANGE
    bad = ~((arr[:, 0] >= xlo) & (arr[:, 0] <= xhi) & (arr[:, 1] >= ylo) & (arr[:, 1] <= yhi))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError(
            f"corner {i} = {arr[i].tolist()} m is outside the task workspace "
            f"x in [{xlo}, {xhi}] m, y in [{ylo}, {yhi}] m (robot base frame)"
        )


def _validate_duration(duration: float) -> None:
    lo, hi = DURATION_RANGE
    if not (math.isfinite(duration) and lo <= duration <= hi):
        raise ConfigError(f"duration = {duration!r} s is outside [{lo}, {hi}] s")


def named_task(name: str, duration: float = 10.0) -> DesiredMotion:
    """Task 1 (``triangle``) or Task 2 (``rectangle``) of the paper's experiment."""
    if name not in NAMED_TASKS:
        raise ConfigError(f"unknown task {name!r}; known: {', '.join(NAMED_TASKS)}")
    return DesiredMotion(np.array(NAMED_TASKS[name]), duration=duration, name=name)
