"""Drag-to-force: the spring law, its clamp, who holds a handle, and that every way a drag
ends releases the force at once."""

from __future__ import annotations

import math

import pytest

from web import forces
from web.forces import MAX_FORCE, DragSpring, spring_force


def test_spring_force_is_gain_times_planar_pull() -> None:
    assert spring_force((0.5, 0.0, 0.4), (0.55, -0.02, 0.9), 100.0) == pytest.approx((5.0, -2.0))


def test_spring_force_is_clamped_to_30_newtons_keeping_its_direction() -> None:
    fx, fy = spring_force((0.0, 0.0, 0.0), (3.0, 4.0, 0.0), 1000.0)
    assert math.hypot(fx, fy) == pytest.approx(MAX_FORCE)
    assert fx / fy == pytest.approx(3 / 4)


def test_spring_force_refuses_a_negative_or_infinite_gain() -> None:
    for gain in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="gain must be"):
            spring_force((0, 0, 0), (1, 0, 0), gain)


def test_non_finite_positions_give_no_force() -> None:
    assert spring_force((0.0, 0.0, 0.0), (math.inf, 0.0, 0.0), 100.0) == (0.0, 0.0)


class Recorder:
    def __init__(self) -> None:
        self.sent: list[tuple[tuple[float, float], object]] = []
        self.released: list[object] = []

    def spring(self, clock: list[float] | None = None) -> DragSpring:
        now = clock if clock is not None else [1000.0]
        return DragSpring(
            lambda f, o: self.sent.append((f, o)), self.released.append, clock=lambda: now[0]
        )


def test_grab_move_release_sends_forces_then_clears() -> None:
    rec = Recorder()
    spring = rec.spring()
    assert spring.grab(1, "ther", (0.5, 0.6, 0.4), (0.5, 0.6, 0.4), (0.5, 0.6, 0.4))
    spring.move(1, (0.5, 0.6, 0.4), (0.6, 0.6, 0.4), (0.5, 0.6, 0.4))
    spring.let_go(1)
    assert [f for f, _ in rec.sent] == [pytest.approx((0.0, 0.0)), pytest.approx((10.0, 0.0))]
    assert rec.released == ["ther"]
    assert not spring.active
    assert spring.last_force == (0.0, 0.0)


def test_a_second_client_cannot_take_a_held_handle_nor_release_it() -> None:
    rec = Recorder()
    spring = rec.spring()
    spring.grab(1, "ther", (0, 0, 0), (0.1, 0, 0), (0, 0, 0))
    assert not spring.grab(2, "other", (0, 0, 0), (0.2, 0, 0), (0, 0, 0))
    spring.move(2, (0, 0, 0), (0.3, 0, 0), (0, 0, 0))
    spring.let_go(2)
    assert spring.active  # still held by client 1
    assert rec.released == []
    assert all(owner == "ther" for _, owner in rec.sent)


def test_tick_recomputes_the_force_from_where_the_handle_is_now() -> None:
    rec = Recorder()
    spring = rec.spring()
    spring.grab(1, "ther", (0.52, 0.6, 0.4), (0.7, 0.6, 0.4), (0.5, 0.6, 0.4))  # 2 cm grab offset
    spring.tick((0.6, 0.6, 0.4))  # the handle moved 10 cm toward the pointer
    assert rec.sent[-1][0] == pytest.approx((100.0 * (0.7 - 0.62), 0.0))


def test_a_drag_without_client_events_is_released_after_the_hold_limit() -> None:
    rec = Recorder()
    now = [1000.0]
    spring = rec.spring(now)
    spring.grab(1, "ther", (0, 0, 0), (0.1, 0, 0), (0, 0, 0))
    now[0] += forces.HOLD_LIMIT + 0.1
    spring.alive(1)  # answering heartbeats does not keep a drag that never moves for ever
    spring.tick((0, 0, 0))
    assert rec.released == ["ther"]
    assert not spring.active


def test_a_silent_client_loses_its_force_after_the_liveness_bound() -> None:
    rec = Recorder()
    now = [1000.0]
    spring = rec.spring(now)
    spring.grab(1, "ther", (0, 0, 0), (0.1, 0, 0), (0, 0, 0))
    now[0] += forces.LIVENESS - 0.01
    spring.tick((0, 0, 0))
    assert len(rec.sent) == 2  # still fresh: re-sent
    now[0] += 0.02
    spring.tick((0, 0, 0))
    spring.tick((0, 0, 0))
    assert rec.released == ["ther"]  # released once, and nothing re-sent
    assert len(rec.sent) == 2
    assert spring.last_force == (0.0, 0.0)
    assert spring.active  # the grip stays: the mouse button may still be down


def test_a_heartbeat_answer_keeps_the_drag_and_revives_a_suspended_one() -> None:
    rec = Recorder()
    now = [1000.0]
    spring = rec.spring(now)
    spring.grab(1, "ther", (0, 0, 0), (0.1, 0, 0), (0, 0, 0))
    for _ in range(10):  # 2 s without drag events, the client answering every 0.2 s
        now[0] += 0.2
        spring.alive(1)
        spring.tick((0, 0, 0))
    assert rec.released == []
    assert len(rec.sent) == 11
    now[0] += 1.0
    spring.tick((0, 0, 0))
    assert rec.released == ["ther"]
    spring.alive(2)  # another client's answer proves nothing about this drag
    spring.tick((0, 0, 0))
    assert len(rec.sent) == 11
    spring.alive(1)
    spring.tick((0, 0, 0))
    assert len(rec.sent) == 12


def test_let_go_of_nobody_releases_whoever_holds_the_handle() -> None:
    rec = Recorder()
    spring = rec.spring()
    spring.grab(7, "ther", (0, 0, 0), (0.1, 0, 0), (0, 0, 0))
    spring.let_go(None)
    assert rec.released == ["ther"]
