"""Therapist-informed via-points: mean rule, accumulation bound and covariance (paper eq.
"deriving via-points").

Mean, as printed: mu(t') = beta (x_e(t') - mu_w(t')) f_hat + x_r(t'), read as an ILC update with
the correction Delta along the force direction:

* 'project'     Delta = beta f_hat f_hat^T e        (default; rotation-equivariant)
* 'elementwise' Delta = beta e * f_hat              (literal element-wise product)
* 'full'        Delta = beta e                      (ignores the direction)

with e = x_e(t') - mu_w(t').  Then, per :class:`policy.config.AccumulationBound` and
``max_shift``:

1. ||Delta|| <= max_shift (clamp of the per-iteration correction);
2. mu_v = x_e + carry_gain (x_r - x_e) + Delta  (carry_gain = 1 is the paper's x_r + Delta);
3. ||mu_v - x_e|| <= max_offset (radial clamp).

The speed governor (third mechanism) acts on the whole reference, see ``policy.update``.

Covariance (``cov_mode``): 'paper' Sigma_hat_GMR(t'), 'paper_kmp' the prior KMP covariance at
t', 'scaled' gamma Sigma_hat_GMR(t'), 'fixed' sigma^2 I.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policy._arrays import FloatArray
from policy.config import AccumulationBound, ViaPointConfig
from policy.errors import PolicyError

CovarianceAt = Callable[[FloatArray], FloatArray]
"""Maps times (L,) [s] to covariances (L, d, d) [m^2]."""


def correction(error: FloatArray, direction: FloatArray, beta: float, mode: str) -> FloatArray:
    """The correction Delta for errors e (L, d) [m] and unit force directions (L, d).

    Returns
    -------
    ndarray, shape (L, d)
        Delta [m] per ``mode`` ('project', 'elementwise' or 'full').
    """
    if mode == "project":
        along = np.einsum("ld,ld->l", direction, error)
        return beta * along[:, None] * direction
    if mode == "elementwise":
        return beta * error * direction
    return beta * error


def clamp_norm(vectors: FloatArray, limit: float | None) -> FloatArray:
    """Scale rows of ``vectors`` (L, d) whose norm exceeds ``limit`` back onto the limit."""
    if limit is None:
        return vectors
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    factor = np.minimum(1.0, limit / np.maximum(norms, 1e-300))
    return vectors * factor


def bounded_mean(
    delta: FloatArray, x_e: FloatArray, x_r: FloatArray, bound: AccumulationBound
) -> FloatArray:
    """Via-point means (L, d) [m] from corrections Delta, desired x_e(t') and reference x_r(t')."""
    offset = bound.carry_gain * (x_r - x_e) + delta
    return x_e + clamp_norm(offset, bound.max_offset)


def therapist_via_means(
    directions: FloatArray,
    x_e: FloatArray,
    mu_w: FloatArray,
    x_r: FloatArray,
    config: ViaPointConfig,
) -> FloatArray:
    """Means of therapist via-points.

    Parameters
    ----------
    directions : ndarray, shape (L, d)
        Unit force directions f_hat.
    x_e, mu_w, x_r : ndarray, shape (L, d)
        Desired motion, patient GMR mean and current reference at the via times t' [m].
    config : ViaPointConfig
        beta, direction mode, shift clamp and accumulation bound.

    Returns
    -------
    ndarray, shape (L, d)
        mu(t') [m].
    """
    delta = correction(x_e - mu_w, directions, config.beta, config.direction_mode)
    return bounded_mean(clamp_norm(delta, config.max_shift), x_e, x_r, config.accumulation)


def via_covariances(
    times: FloatArray,
    mode: str,
    config: ViaPointConfig,
    gmr_cov: CovarianceAt,
    kmp_cov: CovarianceAt | None,
    dim: int,
) -> FloatArray:
    """Covariances (L, d, d) [m^2] of via-points at ``times`` (L,) [s] per ``mode``.

    ``gmr_cov`` gives Sigma_hat_GMR(t); ``kmp_cov`` (needed only for 'paper_kmp') the
    covariance of the KMP over the prior points.
    """
    if mode == "fixed":
        return np.broadcast_to(config.fixed_var * np.eye(dim), (times.size, dim, dim)).copy()
    if mode == "paper_kmp":
        if kmp_cov is None:
            raise PolicyError("cov_mode 'paper_kmp' needs the prior KMP covariance (kmp_cov)")
        return kmp_cov(times)
    scale = config.cov_scale if mode == "scaled" else 1.0
    return scale * gmr_cov(times)
