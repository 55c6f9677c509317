"""Baseline schedules, the torque-rate limiter, deadline pacing and config validation."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
import pytest

from control.config import (
    Baseline1Config,
    Baseline2Config,
    EpisodeConfig,
    LinkConfig,
    PatientConfig,
)
from control.errors import ConfigError
from control.link import SampleLine, realise
from control.pacing import DeadlinePacer
from control.scene import load_scene, reset_home
from control.schedules import ForceTransmission, VariableStiffness
from control.stepping import TorqueRateLimiter

#: A method name the type forbids, passed on purpose: the config must refuse it at run time.
UNKNOWN_METHOD: Any = "magic"


def test_variable_stiffness_spans_kmin_to_kmax_at_a_bounded_rate() -> None:
    vs = VariableStiffness(Baseline1Config(), 0.001)
    assert vs.target(0.0) == 200.0
    assert vs.target(1.0) == pytest.approx(1000.0)
    ks = [vs.step(0.1)[0] for _ in range(1000)]
    assert max(np.diff(ks)) <= 2.0 + 1e-12  # 2000 N/m/s at 1 kHz
    assert ks[-1] > 900.0
    k, d = vs.step(0.1)
    assert d == pytest.approx(1.8 * math.sqrt(k))


def test_force_transmission_gates_with_hysteresis_caps_and_delays() -> None:
    line = SampleLine(realise(LinkConfig(delay=0.1), 2000, 0.001, np.random.default_rng(0)))
    ft = ForceTransmission(Baseline2Config(), 0.001, rate_limit=1e9, link=line)
    out = [ft.step(15.0, 0.0)[0] for _ in range(99)]
    assert max(out) == 0.0  # still inside the 0.1 s link delay
    out = [ft.step(15.0, 0.0)[0] for _ in range(400)]
    assert ft.gate
    assert out[-1] == pytest.approx(15.0, rel=1e-3)
    out = [ft.step(8.0, 0.0)[0] for _ in range(400)]
    assert ft.gate
    assert out[-1] == pytest.approx(8.0, rel=1e-3)
    out = [ft.step(5.0, 0.0)[0] for _ in range(400)]
    assert not ft.gate
    assert out[-1] == 0.0
    [ft.step(50.0, 0.0) for _ in range(400)]
    assert ft.output[0] == pytest.approx(20.0)  # cap


def test_torque_rate_limiter_is_bit_identical_to_mj_step2_when_inactive() -> None:
    def run(limited: bool) -> np.ndarray:
        model = load_scene()
        data = mujoco.MjData(model)
        reset_home(model, data)
        limiter = TorqueRateLimiter(model, data, 1000.0)
        for _ in range(500):
            mujoco.mj_step1(model, data)
            data.ctrl[12:26] = data.qfrc_bias
            limiter.step2() if limited else mujoco.mj_step2(model, data)
        assert limiter.engaged == 0
        return data.qpos.copy()

    assert np.array_equal(run(True), run(False))


def test_torque_rate_limiter_bounds_a_torque_step() -> None:
    model = load_scene()
    data = mujoco.MjData(model)
    reset_home(model, data)
    limiter = TorqueRateLimiter(model, data, 1000.0)
    mujoco.mj_step1(model, data)
    data.ctrl[12:26] = data.qfrc_bias
    limiter.step2()
    before = data.qfrc_actuator.copy()
    mujoco.mj_step1(model, data)
    data.ctrl[12:26] = data.qfrc_bias + 10.0  # a 10 Nm jump on every joint
    limiter.step2()
    assert np.abs(data.qfrc_actuator - before).max() <= 1.0 + 1e-12
    assert limiter.engaged == 1


def test_deadline_pacer_counts_overruns_without_drift() -> None:
    now = [0.0]
    slept: list[float] = []

    def sleep(s: float) -> None:
        slept.append(s)
        now[0] += s

    pacer = DeadlinePacer(0.001, clock=lambda: now[0], sleep=sleep)
    pacer.start()
    for k in range(1000):
        now[0] += 0.0002 if k != 500 else 0.0035  # one slow step of 3.5 ms
        pacer.wait()
    assert 1 <= pacer.overruns <= 3  # the slow step and the steps that catch up
    assert now[0] == pytest.approx(1.0, abs=1e-9)  # no drift: back on the grid


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PatientConfig(stiffness=-1.0), "patient stiffness"),
        (lambda: PatientConfig(shrink=5.0), "patient shrink"),
        (lambda: Baseline1Config(k_min=500.0, k_max=100.0), "baseline1 k_max"),
        (lambda: Baseline2Config(gate_on=5.0, gate_off=7.0), "baseline2 gate_off"),
        (lambda: EpisodeConfig(method=UNKNOWN_METHOD), "known: proposed, baseline1"),
        (lambda: EpisodeConfig(stage=3), "known: 1, 2"),
        (lambda: PatientConfig(noise_std=float("nan")), "patient noise_std"),
    ],
)
def test_bad_parameters_name_the_field_and_range(factory: Callable[[], object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        factory()
