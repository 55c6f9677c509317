"""Policy-update benchmark: the full update against a 400 x 400 Cholesky, one BLAS thread.

Data: the triangle task (10 s at 1 kHz); the toy patient of ``policy.synthetic`` (lagged,
shrunk, noisy, time-jittered) and the toy therapist pushing at the two interior corners.
Iteration 0 runs on x_e; the timed update is iteration 1's, as the therapy loop runs it: 5 new
episodes on the reference built after iteration 0, ``PolicyConfig.study_default()``, warm start
from iteration 0's GMM.  A cold-start update (no previous GMM) is timed too.  Each repeat times
one Cholesky (``np.linalg.cholesky`` of an SPD 400 x 400 matrix), one warm and one cold update,
interleaved, so all three see the same machine load.  Goal: update <= 20 x Cholesky.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from policy._threads import single_blas_thread
from policy.config import PolicyConfig
from policy.reference import reference_from_desired
from policy.synthetic import ToyTherapist, toy_demonstrations, triangle_task
from policy.update import update_policy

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
        ``update_median_s``, ``update_cold_median_s``, ``cholesky_median_s`` [s], ``ratio`` and
        ``ratio_cold`` (update / Cholesky), ``goal_ratio``, ``meets_goal``, ``repeats``,
        ``n_episodes``, ``episode_duration_s``, ``rate_hz``, ``n_via_points``.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    gen = np.random.default_rng(0) if rng is None else rng
    task, config, therapist = triangle_task(), PolicyConfig.study_default(), ToyTherapist()
    x_e = reference_from_desired(task)
    first = update_policy(
        toy_demonstrations(task, x_e, gen, 5, therapist=therapist), task, x_e, config
    )
    demos = toy_demonstrations(task, first.reference, gen, 5, therapist=therapist)
    spd = _spd_matrix(gen, _CHOLESKY_SIZE)

    def warm() -> object:
        return update_policy(demos, task, first.reference, config, previous_gmm=first.gmm)

    def cold() -> object:
        return update_policy(demos, task, first.reference, config)

    with single_blas_thread():
        warm(), cold(), np.linalg.cholesky(spd)  # warm-up: caches, first-call overheads
        times = np.array(
            [
                (_timed(lambda: np.linalg.cholesky(spd)), _timed(warm), _timed(cold))
                for _ in range(repeats)
            ]
        )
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
        "n_via_points": len(warm().via_points),  # type: ignore[attr-defined]
    }


def format_policy_benchmark(result: dict[str, Any]) -> str:
    """Human-readable summary of :func:`run_policy_benchmark` output."""
    verdict = "meets" if result["meets_goal"] else "MISSES"
    return "\n".join(
        [
            f"policy update benchmark (1 BLAS thread, {result['repeats']} repeats, medians; "
            f"{result['n_episodes']} episodes of {result['episode_duration_s']:g} s at "
            f"{result['rate_hz']:g} Hz, {result['n_via_points']} via-points)",
            f"  cholesky 400x400      {result['cholesky_median_s'] * 1e3:8.2f} ms",
            f"  update (warm start)   {result['update_median_s'] * 1e3:8.2f} ms   "
            f"ratio {result['ratio']:6.1f}x",
            f"  update (cold start)   {result['update_cold_median_s'] * 1e3:8.2f} ms   "
            f"ratio {result['ratio_cold']:6.1f}x",
            f"  goal: update <= {result['goal_ratio']:g} x cholesky -> {verdict} (warm start)",
        ]
    )
