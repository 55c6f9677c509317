"""Simulated humans: band physics, intent saturation, noise statistics, therapist rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.config import BandConfig, PatientConfig, TherapistConfig, band_for_stage
from control.errors import ConfigError
from control.humans import SimulatedTherapist, band_force, ou_noise, preferred_path, saturate
from control.tasks import named_task


def test_band_is_slack_below_rest_length_and_piecewise_linear_above() -> None:
    band = BandConfig(force_100=16.5, force_200=24.5, anchor=(0.95, 0.0, 0.4), rest_length=0.35)
    assert band_force(0.70, 0.0, band) == (0.0, 0.0)  # 0.25 m < L0
    fx, fy = band_force(0.95 - 0.70, 0.0, band)  # 0.70 m: 100 %
    assert fx == pytest.approx(16.5)
    assert fy == 0.0
    fx, _ = band_force(0.95 - 1.05, 0.0, band)  # 1.05 m: 200 %
    assert fx == pytest.approx(24.5)
    fx, fy = band_force(0.95 - 0.35 * 1.5 / math.sqrt(2), -0.35 * 1.5 / math.sqrt(2), band)
    assert math.hypot(fx, fy) == pytest.approx(16.5 * 0.5)  # 50 %: first slope
    assert fy > 0.0  # pulls toward the anchor


def test_stage_two_band_is_stiffer_than_stage_one() -> None:
    assert band_for_stage(2).force_100 > band_for_stage(1).force_100
    with pytest.raises(ConfigError, match="known stages"):
        band_for_stage(3)


def test_intent_saturates_by_norm() -> None:
    fx, fy = saturate(30.0, 40.0, 20.0)
    assert math.hypot(fx, fy) == pytest.approx(20.0)
    assert fx / fy == pytest.approx(0.75)
    assert saturate(3.0, 4.0, 20.0) == (3.0, 4.0)


def test_preferred_path_is_lagged_shrunk_and_rounded() -> None:
    task = named_task("triangle")
    cfg = PatientConfig()
    t = task.time_grid(0.001)
    pref = preferred_path(task, t, cfg)
    corner_b = task.key_points[0]
    assert np.linalg.norm(pref - corner_b, axis=1).min() > 0.02  # cuts the corner short
    spread_pref = np.linalg.norm(pref - task.centroid, axis=1).max()
    spread_task = np.linalg.norm(task.corners - task.centroid, axis=1).max()
    assert spread_pref < 0.9 * spread_task


def test_ou_noise_has_the_configured_std_and_is_seeded() -> None:
    a = ou_noise(200_000, 0.001, 1.0, 0.3, np.random.default_rng(1))
    b = ou_noise(200_000, 0.001, 1.0, 0.3, np.random.default_rng(1))
    assert np.array_equal(a, b)
    assert a.std(axis=0) == pytest.approx([1.0, 1.0], rel=0.15)


def test_therapist_pushes_once_per_missed_key_point_toward_it() -> None:
    task = named_task("triangle")
    cfg = TherapistConfig()
    th = SimulatedTherapist(task, cfg, 0.001, 10001)
    far = task.key_points[0] + np.array([-0.05, 0.0])  # 5 cm short of corner B, on C exactly
    near_b = task.key_times[0] + 1.0
    forces = [
        th.force(k, *(far if k * 0.001 < near_b else task.key_points[1]))
        if th.busy[k]
        else (0.0, 0.0)
        for k in range(10001)
    ]
    f = np.array(forces)
    assert th.interventions == 1
    assert np.linalg.norm(f, axis=1).max() == pytest.approx(cfg.peak_force, rel=1e-3)
    assert f[:, 0].max() > 0.0
    assert np.abs(f[:, 1]).max() < 1e-9


def test_therapist_stays_passive_when_the_motion_hits_the_key_points() -> None:
    task = named_task("rectangle")
    th = SimulatedTherapist(task, TherapistConfig(), 0.001, 10001)
    for k in range(10001):
        if th.busy[k]:
            i = int(np.argmin(np.abs(task.key_times - k * 0.001)))
            assert th.force(k, *task.key_points[i]) == (0.0, 0.0)
    assert th.interventions == 0
