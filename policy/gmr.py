"""Gaussian mixture regression of x on t, vectorised over query times (paper Sec. IV-B:
the conditional mean mu_hat_n and covariance Sigma_hat_n of the patient's motion preference).

For component c with blocks (t, x):

* activation  h_c(t) = pi_c N(t | mu_c^t, s_c) / sum_k pi_k N(t | mu_k^t, s_k)  (log space)
* mean        m_c(t) = mu_c^x + Sigma_c^xt (t - mu_c^t) / s_c
* covariance  V_c = Sigma_c^xx - Sigma_c^xt Sigma_c^tx / s_c

and the mixture moments follow the law of total covariance,
mu_hat = sum_c h_c m_c and Sigma_hat = sum_c h_c (V_c + (m_c - mu_hat)(m_c - mu_hat)^T).
This equals the ``gmr`` package's ``condition(...).to_mvn()`` (tested to 1e-9).
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from policy._arrays import FloatArray
from policy.errors import PolicyError
from policy.gmm import GMMParams


def gmr(params: GMMParams, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Conditional mean and covariance of x given t.

    Parameters
    ----------
    params : GMMParams
        Mixture over [t, x] (time first).
    t : ndarray, shape (Q,)
        Query times [s].

    Returns
    -------
    mean : ndarray, shape (Q, d)
        mu_hat(t) [m].
    cov : ndarray, shape (Q, d, d)
        Sigma_hat(t) [m^2], symmetrised.
    """
    tq = np.asarray(t, dtype=float)
    if tq.ndim != 1:
        raise PolicyError(f"t must have shape (Q,), got {tq.shape}")
    h = activations(params, tq)
    cond_means, cond_covs = _component_conditionals(params, tq)
    mean = np.einsum("qc,qcd->qd", h, cond_means)
    dev = cond_means - mean[:, None, :]
    cov = np.einsum("qc,cij->qij", h, cond_covs) + np.einsum("qc,qci,qcj->qij", h, dev, dev)
    return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))


def activations(params: GMMParams, t: FloatArray) -> FloatArray:
    """Responsibilities h_c(t) of the components for the time input.

    Returns
    -------
    ndarray, shape (Q, C)
        Rows sum to one.
    """
    mu_t = params.means[:, 0]
    var_t = params.covariances[:, 0, 0]
    log_w = np.log(params.weights) - 0.5 * np.log(2.0 * np.pi * var_t)
    log_p = log_w[None, :] - 0.5 * (t[:, None] - mu_t[None, :]) ** 2 / var_t[None, :]
    return np.exp(log_p - logsumexp(log_p, axis=1, keepdims=True))


def _component_conditionals(params: GMMParams, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per-component conditional means (Q, C, d) and covariances (C, d, d)."""
    mu_t = params.means[:, 0]
    var_t = params.covariances[:, 0, 0]
    cov_xt = params.covariances[:, 1:, 0]
    gain = cov_xt / var_t[:, None]
    means = params.means[None, :, 1:] + gain[None, :, :] * (t[:, None] - mu_t[None, :])[..., None]
    covs = params.covariances[:, 1:, 1:] - np.einsum("ci,cj->cij", gain, cov_xt)
    return means, covs
