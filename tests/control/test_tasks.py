"""Desired motions: the paper's two tasks, minimum-jerk sides that stop at every corner,
and polygon validation that says what would have worked."""

from __future__ import annotations

import numpy as np
import pytest

from control.errors import ConfigError
from control.tasks import DesiredMotion, named_task


def test_triangle_and_rectangle_have_the_published_corners_and_key_points() -> None:
    tri, rect = named_task("triangle"), named_task("rectangle")
    np.testing.assert_allclose(tri.key_points, [[0.65, 0.0], [0.40, 0.15]])
    np.testing.assert_allclose(rect.key_points, [[0.60, -0.15], [0.60, 0.15], [0.40, 0.15]])
    assert tri.duration == rect.duration == 10.0
    np.testing.assert_allclose(rect.key_times, [2.0, 5.0, 7.0])


def test_motion_stops_at_every_corner_and_returns_to_the_start() -> None:
    task = named_task("triangle")
    pos, vel, _ = task.sample(task.corner_times)
    np.testing.assert_allclose(pos[:-1], task.corners, atol=1e-12)
    np.testing.assert_allclose(pos[-1], task.corners[0], atol=1e-12)
    np.testing.assert_allclose(vel, 0.0, atol=1e-12)


def test_every_side_has_the_same_minimum_jerk_peak_speed() -> None:
    task = named_task("triangle")
    t = task.time_grid(0.001)
    _, vel, _ = task.sample(t)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() == pytest.approx(task.peak_speed, rel=1e-4)
    assert 0.15 < task.peak_speed < 0.18  # prototype anchor 0.166 m/s


def test_velocity_is_the_derivative_of_position() -> None:
    task = named_task("rectangle")
    t = task.time_grid(0.001)
    pos, vel, acc = task.sample(t)
    np.testing.assert_allclose(np.gradient(pos, t, axis=0)[1:-1], vel[1:-1], atol=2e-4)
    np.testing.assert_allclose(np.gradient(vel, t, axis=0)[5:-5], acc[5:-5], atol=2e-3)


@pytest.mark.parametrize(
    ("corners", "duration", "message"),
    [
        ([[0.4, 0.0], [0.5, 0.0]], 10.0, "C >= 3"),
        ([[0.4, 0.0], [0.5, 0.0], [float("nan"), 0.1]], 10.0, "finite"),
        ([[0.4, 0.0], [0.9, 0.0], [0.5, 0.1]], 10.0, "outside the task workspace"),
        ([[0.4, 0.0], [0.5, 0.0], [0.5, 0.1]], 2.0, r"outside \[4.0, 60.0\]"),
        ([[0.3, -0.3], [0.7, -0.3], [0.7, 0.3], [0.3, 0.3]], 4.0, "peak speed"),
        ([[0.4, 0.0], [0.405, 0.0], [0.5, 0.1]], 10.0, "at least 0.02 m"),
    ],
)
def test_invalid_polygons_are_rejected_with_the_reason(
    corners: list[list[float]], duration: float, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        DesiredMotion(np.array(corners), duration=duration)


def test_unknown_task_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="known: triangle, rectangle"):
        named_task("circel")
