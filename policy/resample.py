"""Time grid and resampling of demonstrations onto it (paper: N = 200 waypoints over [0, dT])."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from policy._arrays import FloatArray, interp_rows
from policy.data import Demonstration
from policy.errors import InsufficientDataError, PolicyError


def time_grid(duration: float, n_points: int) -> FloatArray:
    """Uniform grid t_n = (n - 1) dT / (N - 1), n = 1..N.

    Returns
    -------
    ndarray, shape (N,)
        Times [s] from 0 to ``duration`` inclusive.
    """
    if n_points < 2:
        raise PolicyError(f"n_points must be >= 2, got {n_points}")
    return np.linspace(0.0, duration, n_points)


def resample_demonstrations(demos: Sequence[Demonstration], grid: FloatArray) -> FloatArray:
    """Linearly interpolate every demonstration's positions at the grid times.

    Each demonstration must cover the grid to within one grid step at either end (the ends
    are then held constant).

    Returns
    -------
    ndarray, shape (J, N, d)
        Positions [m].
    """
    if len(demos) == 0:
        raise InsufficientDataError("need at least 1 demonstration, got 0")
    dims = {demo.dim for demo in demos}
    if len(dims) != 1:
        raise PolicyError(f"all demonstrations must have the same d, got {sorted(dims)}")
    step = float(grid[1] - grid[0])
    for j, demo in enumerate(demos):
        _require_coverage(j, demo, grid, step)
    return np.stack([interp_rows(grid, demo.t, demo.x) for demo in demos])


def _require_coverage(j: int, demo: Demonstration, grid: FloatArray, step: float) -> None:
    if demo.t[0] > grid[0] + step or demo.t[-1] < grid[-1] - step:
        raise PolicyError(
            f"demonstration {j} covers [{demo.t[0]:.3f}, {demo.t[-1]:.3f}] s but the grid needs "
            f"[{grid[0]:.3f}, {grid[-1]:.3f}] s (to within one grid step {step:.4f} s)"
        )


def joint_samples(grid: FloatArray, positions: FloatArray) -> FloatArray:
    """Stack (t, x) samples for the GMM.

    Parameters
    ----------
    grid : ndarray, shape (N,)
        Times [s].
    positions : ndarray, shape (J, N, d)
        Resampled positions [m].

    Returns
    -------
    ndarray, shape (J * N, 1 + d)
        Rows [t_n, x_{n,j}], time first.
    """
    n_demos, n_points, _ = positions.shape
    times = np.broadcast_to(grid, (n_demos, n_points))[..., None]
    return np.concatenate([times, positions], axis=-1).reshape(n_demos * n_points, -1)
