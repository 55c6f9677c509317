"""KMP: reproduction of the GMR mean, analytic velocity, via-point pull and locality, formulas."""

from __future__ import annotations

import numpy as np
import pytest

from policy import KMPConfig, KMPDatabase, PolicyError, fit_kmp, gmr
from policy.kmp import kernel

from .conftest import Fitted


def _prior(fitted: Fitted) -> KMPDatabase:
    return KMPDatabase(t=fitted.grid, mean=fitted.mu, cov=fitted.sigma)


@pytest.mark.parametrize("center", [True, False])
def test_kmp_without_via_points_reproduces_the_gmr_mean_within_half_a_millimetre(
    fitted: Fitted, center: bool
) -> None:
    model = fit_kmp(_prior(fitted), KMPConfig(center=center), 10.0)
    error = np.linalg.norm(model.mean(fitted.grid) - fitted.mu, axis=1)
    assert np.sqrt(np.mean(error**2)) < 5e-4  # [m]


def test_analytic_kmp_velocity_matches_finite_differences(fitted: Fitted) -> None:
    db = _prior(fitted).insert(np.array([3.5]), np.array([[0.66, 0.01]]), 1e-8 * np.eye(2), 5e-4)
    model = fit_kmp(db, KMPConfig(), 10.0, covariance=False)
    t = np.linspace(0.2, 9.8, 97)
    h = 1e-5
    numeric = (model.mean(t + h) - model.mean(t - h)) / (2 * h)
    np.testing.assert_allclose(model.velocity(t), numeric, rtol=0, atol=1e-6)


def test_batch_prediction_equals_the_direct_kernel_product(fitted: Fitted) -> None:
    model = fit_kmp(_prior(fitted), KMPConfig(), 10.0, covariance=False)
    tq = np.arange(10001) / 1000.0
    k = kernel(tq, model.database.t, model.rho)
    direct_mean = k @ model.alpha + model.offset
    direct_vel = (-2 * model.rho * (tq[:, None] - model.database.t) * k) @ model.alpha
    mean, vel = model.mean_and_velocity(tq)
    np.testing.assert_allclose(mean, direct_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel, direct_vel, rtol=0, atol=1e-12)


def test_mean_and_covariance_equal_the_dense_formulas_with_m_points() -> None:
    rng = np.random.default_rng(3)
    m, d, lam, lam_c, rho = 15, 2, 1.0, 60.0, 2.0
    t = np.sort(rng.uniform(0, 5, m))
    a = rng.standard_normal((m, d, d)) * 0.01
    covs = a @ np.swapaxes(a, 1, 2) + 1e-5 * np.eye(d)
    means = rng.standard_normal((m, d)) * 0.1
    model = fit_kmp(KMPDatabase(t, means, covs), KMPConfig(center=False), 5.0)
    big_k = np.kron(kernel(t, t, rho), np.eye(d))
    big_s = np.zeros((m * d, m * d))
    for j in range(m):
        big_s[j * d : (j + 1) * d, j * d : (j + 1) * d] = covs[j]
    tq = np.array([0.3, 2.2, 4.9])
    k_star = np.kron(kernel(tq, t, rho), np.eye(d))
    mean = k_star @ np.linalg.solve(big_k + lam * big_s, means.ravel())
    inner = k_star @ np.linalg.solve(big_k + lam_c * big_s, k_star.T)
    cov = (m / lam_c) * (np.eye(tq.size * d) - inner)
    np.testing.assert_allclose(model.mean(tq).ravel(), mean, atol=1e-10)
    for q in range(tq.size):
        block = cov[q * d : (q + 1) * d, q * d : (q + 1) * d]
        np.testing.assert_allclose(model.covariance(tq)[q], block, rtol=1e-8, atol=1e-12)


def test_scaled_via_covariance_pulls_95_percent_and_stays_local(fitted: Fitted) -> None:
    t_v = 3.47  # the therapist's via time at the first corner (corner + 0.14 s)
    prior = _prior(fitted)
    before = fit_kmp(prior, KMPConfig(), 10.0, covariance=False)
    shift = np.array([0.045, 0.03])  # requested [m], the size the projection rule asks for
    target = before.mean(np.array([t_v]))[0] + shift
    cov = 1e-3 * gmr(fitted.gmm, np.array([t_v]))[1]
    after = fit_kmp(prior.insert(np.array([t_v]), target, cov, 5e-4), KMPConfig(), 10.0)
    moved = after.mean(np.array([t_v]))[0] - before.mean(np.array([t_v]))[0]
    assert moved @ shift / (shift @ shift) >= 0.95
    far = fitted.grid[np.abs(fitted.grid - t_v) > 1.5]
    change = np.linalg.norm(after.mean(far) - before.mean(far), axis=1)
    assert change.max() <= 0.005  # [m]


def test_inserting_returns_a_new_database_replacing_close_points(fitted: Fitted) -> None:
    prior = _prior(fitted)
    cov = 1e-8 * np.eye(2)
    near = prior.insert(np.array([fitted.grid[40] + 1e-4]), np.array([[0.5, 0.0]]), cov, 5e-4)
    between = prior.insert(
        np.array([0.5 * (fitted.grid[40] + fitted.grid[41])]), np.zeros(2), cov, 5e-4
    )
    assert (prior.size, near.size, between.size) == (200, 200, 201)
    assert np.all(np.diff(between.t) > 0)
    np.testing.assert_array_equal(prior.mean, fitted.mu)


def test_clearing_removes_prior_points_inside_the_windows(fitted: Fitted) -> None:
    cleared = _prior(fitted).remove_within([(0.0, 0.5), (3.17, 3.77)])
    assert not np.any((cleared.t <= 0.5) | ((cleared.t >= 3.17) & (cleared.t <= 3.77)))
    with pytest.raises(PolicyError, match="every database point"):
        _prior(fitted).remove_within([(-1.0, 11.0)])


def test_singular_system_falls_back_to_jitter() -> None:
    t = np.array([0.0, 0.0, 0.0, 1.0])
    db = KMPDatabase(t=t, mean=np.zeros((4, 2)), cov=np.zeros((4, 2, 2)))
    model = fit_kmp(db, KMPConfig(), 1.0)
    assert model.jitter > 0.0
    assert np.all(np.isfinite(model.mean(np.array([0.5]))))


def test_indefinite_covariances_raise_a_clear_error() -> None:
    db = KMPDatabase(
        t=np.array([0.0, 1.0]), mean=np.zeros((2, 2)), cov=-np.ones((2, 1, 1)) * np.eye(2)
    )
    with pytest.raises(PolicyError, match="not positive definite"):
        fit_kmp(db, KMPConfig(), 1.0)


def test_database_shape_errors_name_the_expected_shape() -> None:
    with pytest.raises(
        PolicyError, match=r"KMPDatabase.cov must have shape \(M, d, d\) = \(3, 2, 2\)"
    ):
        KMPDatabase(t=np.arange(3.0), mean=np.zeros((3, 2)), cov=np.zeros((4, 2, 2)))


def test_covariance_needs_a_model_fitted_with_covariance(fitted: Fitted) -> None:
    model = fit_kmp(_prior(fitted), KMPConfig(), 10.0, covariance=False)
    with pytest.raises(PolicyError, match="covariance=False"):
        model.covariance(fitted.grid)


def test_batch_prediction_handles_unsorted_and_sparse_queries(fitted: Fitted) -> None:
    model = fit_kmp(_prior(fitted), KMPConfig(), 10.0, covariance=False)
    tq = np.array([9.7, 0.0, 5.2, 5.2, 2.5, 10.0, 0.3])
    k = kernel(tq, model.database.t, model.rho)
    np.testing.assert_allclose(model.mean(tq), k @ model.alpha + model.offset, rtol=0, atol=1e-12)
