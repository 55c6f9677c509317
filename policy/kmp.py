"""Kernelized movement primitive for time input and position outputs (Huang et al., IJRR 2019).

Database D_U = {(t_j, mu_j, Sigma_j)}, j = 1..M, outputs O = d.  Block kernel
k(t, t') I_d with k(t, t') = exp(-rho (t - t')^2), t in seconds (KMP is not unit-invariant:
keep metres).  With K the (Md x Md) Gram matrix and Sigma = blockdiag(Sigma_j):

* mean        mu(t) = k*(t) (K + lambda Sigma)^-1 mu                     (lambda = lambda_mean)
* velocity    dmu/dt = sum_j -2 rho (t - t_j) k(t, t_j) alpha_j          (analytic)
* covariance  Sigma(t) = (M / lambda_c) (k(t, t) - k*(t) (K + lambda_c Sigma)^-1 k*(t)^T)

with M the number of points actually in the database.  Both systems are solved through
Cholesky factors (with a jitter-retry fallback); no inverse is ever formed.  Inserting
via-points returns a new database: a point within ``replace_tol`` of an existing time replaces
it, otherwise it is appended (robInfLib ``kmp_insertPoint`` semantics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, lapack, solve_triangular

from policy._arrays import FloatArray, frozen_array, require_shape
from policy._threads import single_blas_thread
from policy.config import KMPConfig
from policy.errors import PolicyError

_CHUNK = 512  # query rows per block in batch prediction (keeps the kernel block in cache)
_LOG_CUTOFF = 40.0  # kernel values below exp(-40) ~ 4e-18 are skipped in batch prediction


@dataclass(frozen=True, eq=False)
class KMPDatabase:
    """Reference database of time-indexed Gaussians, sorted by time.

    Attributes
    ----------
    t : ndarray, shape (M,)
        Times [s].
    mean : ndarray, shape (M, d)
        Means [m].
    cov : ndarray, shape (M, d, d)
        Covariances [m^2].
    """

    t: FloatArray
    mean: FloatArray
    cov: FloatArray

    def __post_init__(self) -> None:
        t = frozen_array("KMPDatabase.t", self.t, 1)
        mean = frozen_array("KMPDatabase.mean", self.mean, 2)
        cov = frozen_array("KMPDatabase.cov", self.cov, 3)
        m, d = t.size, mean.shape[1]
        require_shape("KMPDatabase.mean", mean, (m, None), f"(M, d) with M = len(t) = {m}")
        require_shape("KMPDatabase.cov", cov, (m, d, d), f"(M, d, d) = ({m}, {d}, {d})")
        if m == 0:
            raise PolicyError("KMPDatabase needs at least one point, got 0")
        order = np.argsort(t, kind="stable")
        object.__setattr__(self, "t", frozen_array("t", t[order], 1))
        object.__setattr__(self, "mean", frozen_array("mean", mean[order], 2))
        object.__setattr__(self, "cov", frozen_array("cov", cov[order], 3))

    @property
    def size(self) -> int:
        """Number of points M."""
        return int(self.t.size)

    @property
    def dim(self) -> int:
        """Output dimension d."""
        return int(self.mean.shape[1])

    def insert(
        self, t: FloatArray, mean: FloatArray, cov: FloatArray, replace_tol: float
    ) -> KMPDatabase:
        """New database with points (t (L,), mean (L, d), cov (L, d, d)) inserted.

        An inserted point replaces every existing point closer than ``replace_tol`` [s].
        """
        tv = np.atleast_1d(np.asarray(t, dtype=float))
        d, n = self.dim, tv.size
        if np.size(mean) != n * d or np.size(cov) != n * d * d:
            raise PolicyError(
                f"inserting {n} points needs mean (L, d) = ({n}, {d}) and cov (L, d, d) = "
                f"({n}, {d}, {d}), got {np.shape(mean)} and {np.shape(cov)}"
            )
        gaps = np.abs(self.t[:, None] - tv[None, :])
        keep = np.all((gaps >= replace_tol) & (gaps > 0.0), axis=1)
        return KMPDatabase(
            t=np.concatenate([self.t[keep], tv]),
            mean=np.concatenate([self.mean[keep], np.reshape(mean, (n, d))]),
            cov=np.concatenate([self.cov[keep], np.reshape(cov, (n, d, d))]),
        )

    def remove_within(self, intervals: list[tuple[float, float]]) -> KMPDatabase:
        """New database without the points whose time lies in any closed interval [lo, hi] [s]."""
        drop = np.zeros(self.size, dtype=bool)
        for lo, hi in intervals:
            drop |= (self.t >= lo) & (self.t <= hi)
        if drop.all():
            raise PolicyError("clearing would remove every database point; shorten the windows")
        return KMPDatabase(t=self.t[~drop], mean=self.mean[~drop], cov=self.cov[~drop])


def kernel(tq: FloatArray, tj: FloatArray, rho: float) -> FloatArray:
    """Gram block k(tq, tj) = exp(-rho (tq - tj)^2), shape (Q, M)."""
    r = np.subtract.outer(tq, tj)
    np.square(r, out=r)
    r *= -rho
    return np.exp(r, out=r)


@dataclass(frozen=True, eq=False)
class KMPModel:
    """A fitted KMP.  Build with :func:`fit_kmp`.

    Attributes
    ----------
    database : KMPDatabase
        The points D_U.
    rho : float
        Kernel precision [1/s^2].
    offset : ndarray, shape (d,)
        Constant subtracted from the means before solving [m] (zeros if not centred).
    alpha : ndarray, shape (M, d)
        (K + lambda Sigma)^-1 (mu - offset), reshaped point-major.
    lambda_cov : float
        lambda_c of the covariance.
    config : KMPConfig
        Settings it was fitted with.
    duration : float
        Episode duration dT it was fitted for [s].
    mean_factor : ndarray, shape (Md, Md)
        Cholesky factor of K + lambda Sigma (lower triangle valid).
    cov_factor : ndarray, shape (Md, Md) or None
        Cholesky factor of K + lambda_c Sigma (lower triangle valid), if fitted with covariance.
    jitter : float
        Largest diagonal jitter a factorisation needed [m^2] (0 when none).
    """

    database: KMPDatabase
    rho: float
    offset: FloatArray
    alpha: FloatArray
    lambda_cov: float
    config: KMPConfig
    duration: float
    mean_factor: FloatArray
    cov_factor: FloatArray | None
    jitter: float = 0.0

    def mean(self, tq: FloatArray) -> FloatArray:
        """KMP mean at times ``tq`` (Q,) [s]; returns (Q, d) [m]."""
        return self.mean_and_velocity(tq)[0]

    def velocity(self, tq: FloatArray) -> FloatArray:
        """Analytic time derivative of the mean at ``tq`` (Q,); returns (Q, d) [m/s]."""
        return self.mean_and_velocity(tq)[1]

    def mean_and_velocity(self, tq: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean (Q, d) [m] and velocity (Q, d) [m/s] in one pass over the kernel."""
        tq = np.asarray(tq, dtype=float)
        return predict_batch(self.database.t, self.rho, [self.alpha], tq, self.offset)[0]

    def solve_means(self, means: FloatArray) -> FloatArray:
        """Coefficients alpha (M, d) for other database means (M, d) [m], same factorisation.

        KMP is linear in the means, so this costs two triangular solves, not a refit.
        """
        rhs = (np.asarray(means, dtype=float) - self.offset).ravel()
        alpha = cho_solve((self.mean_factor, True), rhs, check_finite=False)
        return alpha.reshape(self.database.size, self.database.dim)

    def covariance(self, tq: FloatArray) -> FloatArray:
        """KMP covariance at ``tq`` (Q,); returns (Q, d, d) [m^2].

        Raises
        ------
        PolicyError
            If the model was fitted without covariance.
        """
        if self.cov_factor is None:
            raise PolicyError("this KMPModel was fitted with covariance=False; refit with True")
        tq = np.asarray(tq, dtype=float)
        d, m = self.database.dim, self.database.size
        kq = block_kernel(kernel(tq, self.database.t, self.rho), d)  # (Qd, Md)
        v = solve_triangular(self.cov_factor, kq.T, lower=True, check_finite=False)
        v3 = v.reshape(m * d, tq.size, d)
        cov = (m / self.lambda_cov) * (np.eye(d) - np.einsum("kqi,kqj->qij", v3, v3))
        return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def fit_kmp(
    database: KMPDatabase, config: KMPConfig, duration: float, *, covariance: bool = True
) -> KMPModel:
    """Fit the KMP mean (and optionally the covariance factor) on ``database``.

    Parameters
    ----------
    database : KMPDatabase
        D_U with M points.
    config : KMPConfig
        lambda_mean, lambda_cov, rho and centring.
    duration : float
        Episode duration dT [s] (used only with ``kernel_rho_ref_duration``).
    covariance : bool
        Also factor K + lambda_c Sigma for :meth:`KMPModel.covariance`.
    """
    with single_blas_thread():
        return _fit(database, config, duration, covariance)


def _fit(database: KMPDatabase, config: KMPConfig, duration: float, covariance: bool) -> KMPModel:
    rho = config.rho_for(duration)
    gram_t = kernel(database.t, database.t, rho)
    offset = database.mean.mean(axis=0) if config.center else np.zeros(database.dim)
    tries = config.max_jitter_tries
    factor, jitter = _factor(gram_t, database.cov, config.lambda_mean, tries)
    alpha = cho_solve((factor, True), (database.mean - offset).ravel(), check_finite=False)
    cov_factor = None
    if covariance:
        cov_factor, jitter_c = _factor(gram_t, database.cov, config.lambda_cov, tries)
        jitter = max(jitter, jitter_c)
    return KMPModel(
        database=database,
        rho=rho,
        offset=offset,
        alpha=alpha.reshape(database.size, database.dim),
        lambda_cov=config.lambda_cov,
        config=config,
        duration=duration,
        mean_factor=factor,
        cov_factor=cov_factor,
        jitter=jitter,
    )


def block_kernel(gram_t: FloatArray, d: int) -> FloatArray:
    """k (Q, M) -> k kron I_d, shape (Q d, M d), point-major (cheaper than ``np.kron``)."""
    q, m = gram_t.shape
    out = np.zeros((q, d, m, d))
    for a in range(d):
        out[:, a, :, a] = gram_t
    return out.reshape(q * d, m * d)


def _system(gram_t: FloatArray, covs: FloatArray, lam: float) -> FloatArray:
    """K + lam blockdiag(covs) for K = gram_t kron I_d, shape (M d, M d)."""
    m, d, _ = covs.shape
    system = block_kernel(gram_t, d)
    view = system.reshape(m, d, m, d)
    idx = np.arange(m)
    view[idx, :, idx, :] += lam * covs
    return system


def _factor(
    gram_t: FloatArray, covs: FloatArray, lam: float, tries: int
) -> tuple[FloatArray, float]:
    """Cholesky factor of K + lam blockdiag(covs), retrying with growing diagonal jitter.

    Returns the ``cho_factor`` array (lower triangle valid, upper triangle undefined) and the
    jitter used [m^2].
    """
    jitter = 0.0
    for attempt in range(tries + 1):
        system = _system(gram_t, covs, lam)
        if attempt:
            scale = float(np.trace(system)) / system.shape[0]
            jitter = scale * 10.0 ** (2 * attempt - 14)
            system[np.diag_indices_from(system)] += jitter
        # The system is symmetric, so its transpose is the same matrix in Fortran order:
        # LAPACK factors it in place without the copy scipy's cho_factor would make.
        factor, info = lapack.dpotrf(system.T, lower=1, clean=0, overwrite_a=1)
        if info == 0:
            return factor, jitter
    raise PolicyError(
        f"KMP system is not positive definite even with jitter {jitter:.3g} m^2; check that "
        "every database covariance is symmetric positive definite"
    )


def predict_batch(
    tj: FloatArray, rho: float, alphas: list[FloatArray], tq: FloatArray, offset: FloatArray
) -> list[tuple[FloatArray, FloatArray]]:
    """Mean and velocity at ``tq`` for several coefficient sets sharing the database times.

    Queries are processed in chunks.  Within a chunk with centre c, u = t - c and v = t_j - c,
    k = exp(-rho u^2) exp(2 rho u v) exp(-rho v^2): the column factor is folded into the
    coefficients and the row factor applied after the product, so only one exponential pass
    over the (chunk x M) block is needed.  Database points farther than
    sqrt(_LOG_CUTOFF / rho) from the chunk contribute less than e^-40 and are skipped.  The
    velocity uses sum_j (u - v_j) k alpha_j = u (K alpha) - K (v alpha).

    Parameters
    ----------
    tj : ndarray, shape (M,)
        Database times [s], sorted.
    rho : float
        Kernel precision [1/s^2].
    alphas : list of ndarray, shape (M, d)
        Coefficient sets.
    tq : ndarray, shape (Q,)
        Query times [s].
    offset : ndarray, shape (d,)
        Added to every mean [m].

    Returns
    -------
    list of (mean (Q, d) [m], velocity (Q, d) [m/s]), one per entry of ``alphas``.
    """
    coef = np.hstack(alphas)  # (M, n d)
    width = coef.shape[1]
    reach = float(np.sqrt(_LOG_CUTOFF / rho))
    order = None if np.all(np.diff(tq) >= 0) else np.argsort(tq, kind="stable")
    sorted_q = tq if order is None else tq[order]
    out = np.empty((tq.size, 2 * width))
    for lo, hi in _chunks(sorted_q, reach):
        out[lo:hi] = _chunk(tj, rho, coef, sorted_q[lo:hi], reach)
    if order is not None:
        out[order] = out.copy()
    mean = out[:, :width] + np.tile(offset, len(alphas))
    velocity = -2.0 * rho * out[:, width:]
    d = alphas[0].shape[1]
    return [
        (mean[:, i * d : (i + 1) * d], velocity[:, i * d : (i + 1) * d]) for i in range(len(alphas))
    ]


def _chunks(tq: FloatArray, span: float) -> list[tuple[int, int]]:
    """Index ranges of sorted queries: at most _CHUNK queries spanning at most ``span`` [s].

    The span bound keeps the exponents of the factored kernel below ~1.5 * _LOG_CUTOFF.
    """
    ranges, lo = [], 0
    while lo < tq.size:
        hi = min(lo + _CHUNK, int(np.searchsorted(tq, tq[lo] + span, side="right")))
        ranges.append((lo, max(hi, lo + 1)))
        lo = ranges[-1][1]
    return ranges


def _chunk(
    tj: FloatArray, rho: float, coef: FloatArray, tq: FloatArray, reach: float
) -> FloatArray:
    """[K coef, sum_j (t - t_j) k coef_j] for one chunk of queries, shape (Q_c, 2 width)."""
    centre = 0.5 * (tq[0] + tq[-1])
    lo, hi = np.searchsorted(tj, [tq[0] - reach, tq[-1] + reach])
    u, v = tq - centre, tj[lo:hi] - centre
    scaled = coef[lo:hi] * np.exp(-rho * v * v)[:, None]
    block = np.multiply.outer(u, 2.0 * rho * v)
    np.exp(block, out=block)
    prod = block @ np.hstack([scaled, v[:, None] * scaled])
    prod *= np.exp(-rho * u * u)[:, None]
    width = coef.shape[1]
    prod[:, width:] = u[:, None] * prod[:, :width] - prod[:, width:]
    return prod
