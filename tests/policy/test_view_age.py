"""Via-point times under a slow link: a push that reached the patient side late by the view
age is placed, with ``correct_view_age``, where the same push would have been without delay."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from policy import Demonstration, PolicyConfig, PolicyError, TaskSpec, update_policy
from policy import reference_from_desired as desired
from policy.sources import therapist_events

ROUND_TRIP = 0.15  # [s]


def _late(demo: Demonstration, age: float) -> Demonstration:
    """The same episode with its therapist force received ``age`` later, and that age."""
    shift = int(round(age / float(demo.t[1] - demo.t[0])))
    force = np.zeros_like(demo.f_therapist)
    force[shift:] = demo.f_therapist[:-shift]
    return Demonstration(demo.t, demo.x, force, np.full(demo.t.size, age))


def _corrected() -> PolicyConfig:
    base = PolicyConfig.study_default()
    return replace(base, via=replace(base.via, correct_view_age=True))


def _therapist_times(demos: list[Demonstration], task: TaskSpec, cfg: PolicyConfig) -> np.ndarray:
    update = update_policy(demos, task, desired(task), cfg)
    return np.array([v.t for v in update.via_points if v.source == "therapist"])


def test_the_correction_puts_late_pushes_back_where_they_were_seen(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    late = [_late(d, ROUND_TRIP) for d in noisy_triangles]
    on_time = _therapist_times(noisy_triangles, triangle, _corrected())
    uncorrected = _therapist_times(late, triangle, PolicyConfig.study_default())
    corrected = _therapist_times(late, triangle, _corrected())
    assert on_time.size == corrected.size == uncorrected.size > 0
    np.testing.assert_allclose(uncorrected - on_time, ROUND_TRIP, atol=2e-3)
    np.testing.assert_allclose(corrected, on_time, atol=2e-3)


def test_without_a_known_age_nothing_moves(noisy_triangles: list[Demonstration]) -> None:
    plain = therapist_events(noisy_triangles, PolicyConfig.study_default())
    corrected = therapist_events(noisy_triangles, _corrected())  # view_age None: unknown
    assert [e.t_v for e in plain] == [e.t_v for e in corrected]


def test_a_view_age_must_be_finite_and_not_negative(triangle: TaskSpec) -> None:
    t = triangle.t
    with pytest.raises(PolicyError, match="view_age must be finite and >= 0"):
        Demonstration(t, triangle.x_e, np.zeros_like(triangle.x_e), np.full(t.size, -0.1))
    with pytest.raises(PolicyError, match="view_age"):
        Demonstration(t, triangle.x_e, np.zeros_like(triangle.x_e), np.zeros(3))
