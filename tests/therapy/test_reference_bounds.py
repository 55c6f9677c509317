"""The engine plans inside the control worker's own limits and reports what became of every
therapist push (the record and the screens show it)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

import policy
from control.config import EpisodeConfig, SafetyConfig
from control.episode import validate_reference
from control.tasks import DesiredMotion
from server.therapy.algorithm import TherapyLoop, TherapyPlan
from server.therapy.bridge import worker_bounds
from tests.policy.pushes import Push, pushed_demonstration, random_pushes

TRIANGLE = np.array([[0.40, -0.15], [0.65, 0.0], [0.40, 0.15]])  # [m]


def test_worker_bounds_take_the_tighter_limit_of_policy_and_worker() -> None:
    safety = SafetyConfig(max_reference_speed=0.3)
    bounds = worker_bounds(policy.ReferenceBounds(), safety)
    assert bounds.max_speed == 0.3
    assert bounds.workspace_low[:2] == (0.20, -0.40)  # the worker's y; x agree
    assert bounds.workspace_high[:2] == (0.80, 0.40)  # the worker's box is smaller
    assert worker_bounds(policy.ReferenceBounds(), SafetyConfig()).max_speed == 0.6


def _loop(safety: SafetyConfig, duration: float = 5.0, episodes: int = 5) -> TherapyLoop:
    task = DesiredMotion(TRIANGLE, duration=duration, name="triangle")
    episode = replace(EpisodeConfig(therapist=None), safety=safety)
    return TherapyLoop(
        TherapyPlan(task=task, method="proposed", episodes=episodes, episode=episode)
    )


def _push_iteration(loop: TherapyLoop, rng: np.random.Generator, pushes: list[list[Push]]) -> None:
    reference = policy.Reference(loop.reference.t, loop.reference.position, loop.reference.velocity)
    for p in pushes:
        demo = pushed_demonstration(loop.spec, reference, rng, p, 150.0, 0.03)
        loop.record_outcome(demo, {"M1": 0.0})


def test_hard_pushes_give_references_the_worker_accepts_even_below_its_speed_limit() -> None:
    """The worker's max_reference_speed (0.4 m/s) is below the policy's own 0.6 m/s and below
    3 x the task's peak (0.34 m/s): without the worker's bound in the plan these references
    would fault the worker's next episode."""
    safety = SafetyConfig(max_reference_speed=0.4)
    loop, rng = _loop(safety), np.random.default_rng(5)
    for _ in range(2):
        _push_iteration(loop, rng, [random_pushes(rng, loop.spec, 3) for _ in range(5)])
        result = loop.finish_iteration()
        assert result.rejected is None
        cfg = loop.plan.episode_config(loop.iteration, 0)
        validate_reference(result.next_reference, loop.spec.t, np.zeros(3), cfg)
        assert float(np.linalg.norm(result.next_reference.velocity, axis=1).max()) <= 0.4


def test_the_update_report_lists_each_push_with_its_share_as_plain_data() -> None:
    loop, rng = _loop(SafetyConfig(), duration=6.0, episodes=2), np.random.default_rng(1)
    _push_iteration(loop, rng, [[Push(2.0, 0.6, 0.0, 25.0)], [Push(4.0, 0.6, -22.0, 0.0)]])
    report = json.loads(json.dumps(loop.finish_iteration().update_report(), allow_nan=False))
    pushes = [(c["episode"], round(c["t"])) for c in report["corrections"]]
    assert pushes == [(0, 2), (1, 4)]
    assert all(c["share"] == report["governor"]["scale"] for c in report["corrections"])
    assert all(c["peak_force"] > 20.0 for c in report["corrections"])
