"""Therapist-force events: rising edges, debounce, low-pass, merging across episodes."""

from __future__ import annotations

import numpy as np

from policy import ForceEvent, detect_force_events, merge_events
from policy.events import rising_edges


def _push(t: np.ndarray, start: float, peak: float, direction: np.ndarray) -> np.ndarray:
    s = (t - start) / 0.6
    profile = np.where((s >= 0) & (s <= 1), 0.5 * peak * (1 - np.cos(2 * np.pi * s)), 0.0)
    return profile[:, None] * direction


def test_a_raised_cosine_push_is_one_event_at_its_threshold_crossing() -> None:
    t = np.arange(10001) / 1000.0
    force = _push(t, 3.2, 15.0, np.array([0.6, 0.8]))
    events = detect_force_events(t, force, 10.0, 0.4, 15.0)
    assert len(events) == 1
    crossing = 3.2 + 0.6 * np.arccos(-1.0 / 3.0) / (2 * np.pi)  # 0.5 * 15 (1 - cos) = 10
    assert abs(events[0].t_v - crossing) < 0.003
    np.testing.assert_allclose(events[0].direction, [0.6, 0.8], atol=1e-9)


def test_debounce_ignores_edges_closer_than_min_gap() -> None:
    t = np.arange(0, 2, 0.01)
    norm = np.zeros_like(t)
    norm[[50, 60, 150]] = 20.0  # edges at 0.5, 0.6 and 1.5 s
    assert rising_edges(t, norm, 10.0, 0.4) == [50, 150]
    assert rising_edges(t, norm, 10.0, 0.0) == [50, 60, 150]


def test_lowpass_removes_single_sample_spikes() -> None:
    t = np.arange(5001) / 1000.0
    force = np.zeros((t.size, 2))
    force[2000] = [40.0, 0.0]
    assert detect_force_events(t, force, 10.0, 0.4, None)
    assert not detect_force_events(t, force, 10.0, 0.4, 15.0)


def test_events_of_several_episodes_merge_by_time() -> None:
    def event(t: float, angle: float) -> ForceEvent:
        return ForceEvent(t_v=t, direction=np.array([np.cos(angle), np.sin(angle)]), magnitude=10.0)

    raw = [event(3.30, 0.1), event(6.6, 2.0), event(3.40, -0.1), event(3.35, 0.0), event(6.7, 2.0)]
    merged = merge_events(raw, 0.5)
    assert [m.count for m in merged] == [3, 2]
    assert abs(merged[0].t_v - 3.35) < 1e-12
    assert abs(merged[1].t_v - 6.65) < 1e-12
    np.testing.assert_allclose(merged[0].direction, [1.0, 0.0], atol=1e-12)
    assert abs(np.linalg.norm(merged[1].direction) - 1.0) < 1e-12


def test_direction_window_averages_a_turning_push() -> None:
    t = np.arange(3001) / 1000.0
    force = np.zeros((t.size, 2))
    force[1000:2000, 0] = 20.0
    force[1050:2000, 1] = 20.0  # the push turns 45 degrees 50 ms after its onset
    onset = detect_force_events(t, force, 10.0, 0.4, None)[0]
    averaged = detect_force_events(t, force, 10.0, 0.4, None, direction_window=0.1)[0]
    np.testing.assert_allclose(onset.direction, [1.0, 0.0])
    assert 0.0 < np.arctan2(averaged.direction[1], averaged.direction[0]) < np.pi / 4
