"""The therapist link model: delay, order-preserving jitter, Gilbert-Elliott loss bursts, the
crossing points in the loop, seeding, and what the episode record and meta keep of it."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.config import Baseline2Config, EpisodeConfig, LinkConfig
from control.episode import Testbed
from control.humans import ExternalInput
from control.link import (
    LinkPaths,
    SampleLine,
    burst_rates,
    gilbert_elliott,
    realise,
    realise_lost,
    source_indices,
    transit_times,
)
from control.schedules import ForceTransmission
from control.tasks import DesiredMotion, named_task

DT = 0.001


def _bursts(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in ``lost``."""
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_the_default_link_holds_this_steps_update_and_has_no_age() -> None:
    paths = LinkPaths.build(LinkConfig(), 50, DT, np.random.default_rng(1))
    assert np.array_equal(paths.to_therapist, np.arange(50))
    assert np.array_equal(paths.from_therapist, np.arange(50))
    assert not paths.view_age().any()
    assert LinkConfig(delay=0.0).perfect(DT)  # below one step: the loop's own step


def test_a_constant_delay_shifts_every_update_by_its_steps_beyond_the_first() -> None:
    source = realise(LinkConfig(delay=0.010), 40, DT, np.random.default_rng(0))
    assert np.array_equal(source[:9], [-1] * 9)  # nothing arrived yet: the initial value
    assert np.array_equal(source[9:], np.arange(31))  # 10 steps = the loop's step + 9


@settings(max_examples=40, deadline=None)
@given(
    delay=st.floats(0.0, 0.3),
    jitter=st.floats(0.0, 0.1),
    loss=st.floats(0.0, 0.4),
    burst=st.floats(0.001, 0.2),
    seed=st.integers(0, 2**32 - 1),
)
def test_updates_never_overtake_and_never_arrive_before_the_delay(
    delay: float, jitter: float, loss: float, burst: float, seed: int
) -> None:
    cfg = LinkConfig(delay=delay, jitter=jitter, loss=loss, loss_burst=burst)
    source = realise(cfg, 2000, DT, np.random.default_rng(seed))
    assert np.all(np.diff(source) >= 0)  # the receiver never goes back to an older update
    k = np.arange(source.size)
    held = source >= 0
    min_steps = max(1, round(delay / DT))
    assert np.all(k[held] - source[held] >= min_steps - 1)  # never earlier than the delay


def test_transit_times_are_the_delay_plus_an_exponential_excess() -> None:
    cfg = LinkConfig(delay=0.2, jitter=0.05)
    d = transit_times(cfg, 200_000, np.random.default_rng(3))
    assert d.min() >= 0.2
    assert d.mean() == pytest.approx(0.25, abs=1e-3)
    assert d.std() == pytest.approx(0.05, abs=1e-3)


def test_order_preservation_only_lengthens_the_jittered_delays() -> None:
    cfg = LinkConfig(delay=0.05, jitter=0.02)
    n = 20_000
    source = realise(cfg, n, DT, np.random.default_rng(4))
    held = np.flatnonzero(source >= 0)
    ages = (held - source[held]) * DT
    assert ages.min() >= 0.05 - DT - 1e-12
    assert 0.05 + 0.02 <= ages.mean() < 0.05 + 0.1  # FIFO waits add to the 20 ms mean excess


def test_gilbert_elliott_loss_has_the_asked_rate_and_burst_length() -> None:
    cfg = LinkConfig(loss=0.1, loss_burst=0.02)
    to_bad, to_good = burst_rates(cfg, DT)
    lost = gilbert_elliott(400_000, to_bad, to_good, np.random.default_rng(5))
    assert lost.mean() == pytest.approx(0.1, abs=0.01)
    bursts = _bursts(lost)
    assert bursts.mean() == pytest.approx(20.0, rel=0.1)  # 20 ms at 1 kHz
    # geometric burst lengths: P(length > 2 x mean) = (1 - r)^(2 mean) ~ e^-2
    assert np.mean(bursts > 40) == pytest.approx(math.exp(-2), abs=0.03)


def test_a_lost_update_leaves_the_receiver_on_its_last_value() -> None:
    arrival = np.array([0.0, math.inf, math.inf, 3.0, math.inf, 5.0, 6.0])
    assert source_indices(arrival, 7).tolist() == [0, 0, 0, 3, 3, 5, 6]
    paths = LinkPaths(np.arange(7), source_indices(arrival, 7), DT)
    sent = np.arange(7, dtype=float)[:, None] * np.ones((1, 2))
    assert paths.received(sent)[:, 0].tolist() == [0, 0, 0, 3, 3, 5, 6]
    cfg = LinkConfig(loss=0.2, loss_burst=0.01)
    source, lost = realise_lost(cfg, 50_000, DT, np.random.default_rng(8))
    assert lost == pytest.approx(0.2, abs=0.03)
    assert np.unique(source).size / source.size == pytest.approx(1.0 - lost, abs=1e-3)


def test_the_link_is_seeded_by_the_episode_generator_without_changing_its_draws() -> None:
    cfg = LinkConfig(delay=0.05, jitter=0.02, loss=0.05)
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    first, again = LinkPaths.build(cfg, 3000, DT, a), LinkPaths.build(cfg, 3000, DT, b)
    assert np.array_equal(first.to_therapist, again.to_therapist)
    assert np.array_equal(first.from_therapist, again.from_therapist)
    assert not np.array_equal(first.to_therapist, first.from_therapist)  # two directions
    assert a.random() == np.random.default_rng(11).random()  # the parent stream untouched


def test_the_view_age_is_the_round_trip_behind_the_held_update() -> None:
    paths = LinkPaths.build(LinkConfig(delay=0.030), 200, DT, np.random.default_rng(0))
    age = paths.view_age()
    assert age[100:] == pytest.approx(0.058)  # 29 extra steps each way


def test_baseline2s_line_over_the_link_is_the_old_delay_queue() -> None:
    steps = 37  # the old ForceTransmission: a deque of round(delay / dt) updates
    line = SampleLine(realise(LinkConfig(delay=steps * DT), 500, DT, np.random.default_rng(0)))
    old: deque[tuple[float, float]] = deque([(0.0, 0.0)] * steps, maxlen=steps)
    first_step = (0.0, 0.0)
    values = np.random.default_rng(2).normal(size=(500, 2)).tolist()
    for fx, fy in values:
        expected = old[0]
        old.append((fx, fy))
        got = line.push(fx, fy)
        held, first_step = first_step, got  # the schedule's own first step
        assert held == expected


def test_baseline2_transmits_nothing_once_the_browser_therapist_goes_silent() -> None:
    now = [0.0]
    human = ExternalInput(ttl=0.25, clock=lambda: now[0])
    ft = ForceTransmission(Baseline2Config(), DT, rate_limit=1e9, alive=human.fresh)
    human.set(15.0, 0.0, stamp=0.0)
    out = []
    for k in range(600):
        now[0] = k * DT
        out.append(ft.step(15.0, 0.0)[0])
    assert out[249] == pytest.approx(15.0, rel=1e-3)  # while the input is fresh
    assert max(out[251:]) == 0.0  # zero from the TTL on, not ramped down
    assert not ft.gate


def test_a_browser_inputs_view_age_runs_from_its_arrival() -> None:
    human = ExternalInput()
    for k in range(100):
        if k == 10:
            human.set(5.0, 0.0, seen=0.002)  # arrives at 10 ms, showing the 2 ms frame
        if k == 60:
            human.set(5.0, 0.0, seen=0.055)
        human.read()
    assert human.arrivals == [(10, 0.002), (60, 0.055)]
    age = human.view_age(100, DT)
    assert age[:10].tolist() == [0.0] * 10
    assert age[10:60] == pytest.approx(0.008)
    assert age[60:] == pytest.approx(0.005)


@pytest.fixture(scope="module")
def short() -> DesiredMotion:
    return DesiredMotion(named_task("triangle").corners, duration=4.0, name="triangle")


def test_a_slow_link_delays_the_mirror_and_changes_nothing_else(short: DesiredMotion) -> None:
    bed = Testbed()
    slow = EpisodeConfig(seed=7, therapist=None, link=LinkConfig(delay=0.1))
    record = bed.run_episode(short, slow)
    again = bed.run_episode(short, slow)
    fast = bed.run_episode(short, EpisodeConfig(seed=7, therapist=None))
    assert np.array_equal(record.q_therapist, again.q_therapist)  # same seed, same run
    assert np.array_equal(record.patient_pos, fast.patient_pos)  # the patient's draws unchanged
    assert record.therapist_input_age[300:] == pytest.approx(0.198)  # 99 extra steps each way
    shifted = np.abs(record.therapist_pos[1000:] - fast.therapist_pos[1000 - 99 : -99])
    assert shifted.max() < 1e-4  # the therapist arm: the same motion, 99 steps later [m]
    assert record.meta.link_delay == 0.1
    assert record.meta.link_lost == (0.0, 0.0)
