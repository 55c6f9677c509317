"""Policy-update benchmark: the full update against a 400 x 400 Cholesky, one BLAS thread.

Data: the triangle task (10 s at 1 kHz); the toy patient of ``policy.synthetic`` (lagged,
shrunk, noisy, time-jittered) and the toy therapist pushing at the two interior corners.  A
short therapy loop with ``PolicyConfig.study_default()`` (iteration 0 on x_e) provides the
inputs of the updates after iterations 1, 2 and 3: 5 new episodes each, the reference they ran
on and the previous iteration's GMM.  Repeat r times, interleaved so that all see the same
machine load, one Cholesky (``np.linalg.cholesky`` of an SPD 400 x 400 matrix), the update of
iteration 1 + (r mod 3) as the loop calls it (``previous_gmm`` given; ``fit_gmm`` warm-starts
unless the motion changed too much) and the same update without a previous GMM (cold start).
Goal: update <= 20 x Cholesky.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from policy._threads import single_blas_thread
from policy.config import PolicyConfig
from policy.data import Demonstration, Reference, TaskSpec
from policy.gmm import GMMParams
from policy.reference import reference_from_desired
from policy.synthetic import ToyTherapist, toy_demonstrations, triangle_task
from policy.update import PolicyUpdate, update_policy

GOAL_RATIO = 20.0
_CHOLESKY_SIZE = 400


def _timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _spd_matrix(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


def run_policy_benchmark(
    repeats: int = 15, rng: np.random.Generator | None = None
) -> dict[str, Any]:
    """Time the policy update and a 400 x 400 Cholesky in the same run.

    Parameters
    ----------
    repeats : int
        Timed repetitions of each (after one untimed warm-up).
    rng : numpy.random.Generator, optional
        Source of the synthetic data (default: ``np.random.default_rng(0)``).

    Returns
    -------
    dict
        ``update_median_s`` (previous GMM given, as the loop calls it),
        ``update_cold_median_s`` (no previous GMM), ``cholesky_median_s`` [s], ``ratio`` and
        ``ratio_cold`` (update / Cholesky), ``goal_ratio``, ``meets_goal``, ``repeats``,
        ``n_episodes``, ``episode_duration_s``, ``rate_hz``, ``n_via_points``.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    gen = np.random.default_rng(0) if rng is None else rng
    task, config = triangle_task(), PolicyConfig.study_default()
    inputs = _loop_inputs(task, config, gen, 3)
    spd = _spd_matrix(gen, _CHOLESKY_SIZE)

    def update(k: int, warm: bool) -> PolicyUpdate:
        demos, reference, previous = inputs[k % len(inputs)]
        gmm = previous if warm else None
        return update_policy(demos, task, reference, config, previous_gmm=gmm)

    with single_blas_thread():
        update(0, True), update(0, False), np.linalg.cholesky(spd)  # warm-up: first-call costs
        rows = [
            (
                _timed(lambda: np.linalg.cholesky(spd)),
                _timed(partial(update, r, True)),
                _timed(partial(update, r, False)),
            )
            for r in range(repeats)
        ]
    times = np.array(rows)
    chol, upd, upd_cold = np.median(times, axis=0)
    return {
        "update_median_s": float(upd),
        "update_cold_median_s": float(upd_cold),
        "cholesky_median_s": float(chol),
        "ratio": float(upd / chol),
        "ratio_cold": float(upd_cold / chol),
        "goal_ratio": GOAL_RATIO,
        "meets_goal": bool(upd / chol <= GOAL_RATIO),
        "repeats": repeats,
        "n_episodes": 5,
        "episode_duration_s": task.duration,
        "rate_hz": 1.0 / float(task.t[1] - task.t[0]),
        "n_via_points": len(update(0, True).via_points),
    }


Inputs = tuple[list[Demonstration], Reference, GMMParams]


def _loop_inputs(
    task: TaskSpec, config: PolicyConfig, rng: np.random.Generator, count: int
) -> list[Inputs]:
    """(episodes, reference, previous GMM) of the updates after iterations 1..count."""
    therapist = ToyTherapist()
    reference = reference_from_desired(task)
    update = update_policy(
        toy_demonstrations(task, reference, rng, 5, therapist=therapist), task, reference, config
    )
    inputs = []
    for _ in range(count):
        demos = toy_demonstrations(task, update.reference, rng, 5, therapist=therapist)
        inputs.append((demos, update.reference, update.gmm))
        update = update_policy(demos, task, update.reference, config, previous_gmm=update.gmm)
    return inputs


def format_policy_benchmark(result: dict[str, Any]) -> str:
    """Human-readable summary of :func:`run_policy_benchmark` output."""
    verdict = "meets" if result["meets_goal"] else "MISSES"
    return "\n".join(
        [
            f"policy update benchmark (1 BLAS thread, {result['repeats']} repeats, medians; "
            f"{result['n_episodes']} episodes of {result['episode_duration_s']:g} s at "
            f"{result['rate_hz']:g} Hz, {result['n_via_points']} via-points)",
            f"  cholesky 400x400      {result['cholesky_median_s'] * 1e3:8.2f} ms",
            f"  update (as the loop)  {result['update_median_s'] * 1e3:8.2f} ms   "
            f"ratio {result['ratio']:6.1f}x",
            f"  update (cold start)   {result['update_cold_median_s'] * 1e3:8.2f} ms   "
            f"ratio {result['ratio_cold']:6.1f}x",
            f"  goal: update <= {result['goal_ratio']:g} x cholesky -> {verdict} (as the loop)",
        ]
    )
