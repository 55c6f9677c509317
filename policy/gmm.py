"""GMM on joint (t, x) samples: the patient motion-preference model (paper section
"Patient Motion Preferences Encoding").

The fit uses scikit-learn's ``GaussianMixture`` with full covariances and an explicit,
deterministic initialisation (no random numbers are drawn):

* cold start: time bins -- [t_min, t_max] split into C equal bins, each component initialised
  with the fraction, mean and covariance (+ a small ridge) of its bin's samples (pbdlib's
  ``init_GMM_timeBased``);
* warm start: the previous iteration's model, when given, compatible and still a good
  explanation of the new data (``GMMConfig.warm_start_max_drop``).

With ``standardize`` the data are z-scored first and the parameters mapped back exactly
(mu = s * mu_z + m, Sigma = S Sigma_z S); GMR is affine-equivariant, so this only makes
``reg_covar`` relative and the initialisation scale-free.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from policy._arrays import FloatArray, frozen_array, require_shape
from policy._threads import single_blas_thread
from policy.config import GMMConfig
from policy.errors import InsufficientDataError, PolicyError

_INIT_RIDGE = 1e-4  # ridge on the time-bin covariances, standardised units [-]


@dataclass(frozen=True, eq=False)
class GMMParams:
    """Fitted mixture over z = [t, x] (time first).

    Attributes
    ----------
    weights : ndarray, shape (C,)
        Mixing weights pi_c, summing to one.
    means : ndarray, shape (C, 1 + d)
        Component means [s, m].
    covariances : ndarray, shape (C, 1 + d, 1 + d)
        Component covariances [s^2, s m, m^2].
    n_iter : int
        EM iterations run.
    converged : bool
        Whether EM met its tolerance within ``max_iter``.
    """

    weights: FloatArray
    means: FloatArray
    covariances: FloatArray
    n_iter: int = 0
    converged: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", frozen_array("GMMParams.weights", self.weights, 1))
        object.__setattr__(self, "means", frozen_array("GMMParams.means", self.means, 2))
        covs = frozen_array("GMMParams.covariances", self.covariances, 3)
        object.__setattr__(self, "covariances", covs)
        c, dim = self.means.shape
        require_shape("GMMParams.weights", self.weights, (c,), f"(C,) = ({c},)")
        hint = f"(C, D, D) = ({c}, {dim}, {dim})"
        require_shape("GMMParams.covariances", self.covariances, (c, dim, dim), hint)
        if dim < 2:
            raise PolicyError(f"GMMParams.means must have 1 + d >= 2 columns, got {dim}")

    @property
    def n_components(self) -> int:
        """Number of components C."""
        return int(self.weights.size)

    @property
    def dim(self) -> int:
        """Joint dimension 1 + d."""
        return int(self.means.shape[1])

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (lists), for storage; inverse of :meth:`from_dict`."""
        return {
            "weights": self.weights.tolist(),
            "means": self.means.tolist(),
            "covariances": self.covariances.tolist(),
            "n_iter": self.n_iter,
            "converged": self.converged,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GMMParams:
        """Rebuild from :meth:`to_dict` output."""
        return cls(
            weights=np.asarray(data["weights"], dtype=float),
            means=np.asarray(data["means"], dtype=float),
            covariances=np.asarray(data["covariances"], dtype=float),
            n_iter=int(data.get("n_iter", 0)),
            converged=bool(data.get("converged", True)),
        )


def fit_gmm(samples: FloatArray, config: GMMConfig, previous: GMMParams | None = None) -> GMMParams:
    """Fit a full-covariance GMM to joint samples by EM.

    Parameters
    ----------
    samples : ndarray, shape (n_samples, 1 + d)
        Rows [t, x] (time [s] first, positions [m]).
    config : GMMConfig
        Number of components, EM settings, standardisation, warm start.
    previous : GMMParams, optional
        Model to warm-start from (used when ``config.warm_start`` and the shapes match).

    Returns
    -------
    GMMParams
        Parameters in the original units.
    """
    z = _check_samples(samples, config.n_components)
    center, scale = _standardizer(z, config.standardize)
    zs = (z - center) / scale
    init = time_bin_init(zs, config.n_components)
    if config.warm_start and _compatible(previous, config.n_components, z.shape[1]):
        assert previous is not None
        warm = _to_standard(previous, center, scale)
        if (
            mean_log_likelihood(zs, *warm)
            >= mean_log_likelihood(zs, *init) - config.warm_start_max_drop
        ):
            init = warm
    gm = _run_em(zs, config, *init)
    return GMMParams(
        weights=gm.weights_,
        means=gm.means_ * scale + center,
        covariances=gm.covariances_ * np.outer(scale, scale),
        n_iter=int(gm.n_iter_),
        converged=bool(gm.converged_),
    )


def _check_samples(samples: FloatArray, n_components: int) -> FloatArray:
    z = np.asarray(samples, dtype=float)
    if z.ndim != 2 or z.shape[1] < 2:
        raise PolicyError(f"samples must have shape (n_samples, 1 + d) with d >= 1, got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise PolicyError("samples must be finite; they hold NaN or inf")
    if z.shape[0] < n_components:
        raise InsufficientDataError(
            f"need at least n_components = {n_components} samples, got {z.shape[0]}; "
            "give more demonstrations/waypoints or lower GMMConfig.n_components"
        )
    return z


def _standardizer(z: FloatArray, standardize: bool) -> tuple[FloatArray, FloatArray]:
    if not standardize:
        return np.zeros(z.shape[1]), np.ones(z.shape[1])
    scale = z.std(axis=0)
    scale = np.where(scale > 1e-12 * (1.0 + np.abs(z).max(axis=0)), scale, 1.0)
    return z.mean(axis=0), scale


def _compatible(previous: GMMParams | None, n_components: int, dim: int) -> bool:
    return previous is not None and previous.n_components == n_components and previous.dim == dim


def _to_standard(
    params: GMMParams, center: FloatArray, scale: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    means = (params.means - center) / scale
    covs = params.covariances / np.outer(scale, scale)
    return params.weights / params.weights.sum(), means, covs


def mean_log_likelihood(
    z: FloatArray, weights: FloatArray, means: FloatArray, covs: FloatArray
) -> float:
    """Mean log-density per sample of z (n, D) under the mixture (C,), (C, D), (C, D, D) [nats]."""
    chol = np.linalg.cholesky(covs)
    inv_chol_t = np.swapaxes(np.linalg.inv(chol), 1, 2)  # (C, D, D), D = 1 + d is tiny
    white = (z[None, :, :] - means[:, None, :]) @ inv_chol_t  # (C, n, D)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    const = np.log(weights) - 0.5 * (log_det + z.shape[1] * np.log(2.0 * np.pi))
    log_p = const[:, None] - 0.5 * np.sum(white * white, axis=2)  # (C, n)
    top = log_p.max(axis=0)
    return float(np.mean(top + np.log(np.sum(np.exp(log_p - top), axis=0))))


def time_bin_init(zs: FloatArray, n_components: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Initial weights (C,), means (C, D) and covariances (C, D, D) from C equal time bins.

    Raises
    ------
    InsufficientDataError
        If a time bin holds no sample.
    """
    t = zs[:, 0]
    edges = np.linspace(t.min(), t.max(), n_components + 1)
    labels = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n_components - 1)
    dim = zs.shape[1]
    weights = np.empty(n_components)
    means = np.empty((n_components, dim))
    covs = np.empty((n_components, dim, dim))
    for c in range(n_components):
        members = zs[labels == c]
        if members.shape[0] == 0:
            raise InsufficientDataError(
                f"time bin {c} of {n_components} holds no sample; lower GMMConfig.n_components"
            )
        weights[c] = members.shape[0] / zs.shape[0]
        means[c] = members.mean(axis=0)
        centred = members - means[c]
        covs[c] = centred.T @ centred / members.shape[0] + _INIT_RIDGE * np.eye(dim)
    return weights, means, covs


def _run_em(
    zs: FloatArray, config: GMMConfig, weights: FloatArray, means: FloatArray, covs: FloatArray
) -> GaussianMixture:
    # sklearn wants precisions; these are (1+d)x(1+d) matrices, inverted via their Cholesky.
    chol = np.linalg.cholesky(covs)
    inv_chol = np.linalg.solve(chol, np.broadcast_to(np.eye(covs.shape[1]), covs.shape))
    precisions = np.swapaxes(inv_chol, 1, 2) @ inv_chol
    model = GaussianMixture(
        n_components=config.n_components,
        covariance_type="full",
        reg_covar=config.reg_covar,
        max_iter=config.max_iter,
        tol=config.tol,
        init_params="random_from_data",  # overridden below; avoids sklearn's k-means
        weights_init=weights,
        means_init=means,
        precisions_init=precisions,
        random_state=0,
    )
    with warnings.catch_warnings(), single_blas_thread():
        warnings.simplefilter("ignore", ConvergenceWarning)  # reported as GMMParams.converged
        model.fit(zs)
    return model
