"""GMR: closed-form conditional for one component, equality with the `gmr` package."""

from __future__ import annotations

import numpy as np
from gmr import GMM
from hypothesis import given, settings
from hypothesis import strategies as st

from policy import GMMParams, gmr
from policy.gmr import activations

from .conftest import Fitted


def _random_gaussian(seed: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((1 + d, 1 + d))
    return rng.standard_normal(1 + d), a @ a.T + 0.1 * np.eye(1 + d)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), d=st.integers(1, 3), t=st.floats(-5.0, 5.0))
def test_gmr_with_one_component_equals_closed_form_gaussian_conditional(
    seed: int, d: int, t: float
) -> None:
    mean, cov = _random_gaussian(seed, d)
    params = GMMParams(weights=np.ones(1), means=mean[None], covariances=cov[None])
    mu, sigma = gmr(params, np.array([t]))
    gain = cov[1:, 0] / cov[0, 0]
    expected_mu = mean[1:] + gain * (t - mean[0])
    expected_sigma = cov[1:, 1:] - np.outer(cov[1:, 0], cov[0, 1:]) / cov[0, 0]
    np.testing.assert_allclose(mu[0], expected_mu, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sigma[0], expected_sigma, rtol=1e-10, atol=1e-12)


def test_gmr_mean_and_covariance_equal_the_gmr_package_to_1e9(fitted: Fitted) -> None:
    p = fitted.gmm
    oracle = GMM(
        n_components=p.n_components, priors=p.weights, means=p.means, covariances=p.covariances
    )
    mu_oracle = oracle.predict(np.array([0]), fitted.grid[:, None])
    np.testing.assert_allclose(fitted.mu, mu_oracle, rtol=0, atol=1e-9)
    for n in range(0, fitted.grid.size, 8):  # the oracle conditions one time at a time (slow)
        cond = oracle.condition(np.array([0]), np.array([fitted.grid[n]])).to_mvn()
        np.testing.assert_allclose(fitted.mu[n], cond.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fitted.sigma[n], cond.covariance, rtol=0, atol=1e-9)


def test_gmr_responsibilities_sum_to_one_far_outside_the_data(fitted: Fitted) -> None:
    h = activations(fitted.gmm, np.array([-50.0, 0.0, 5.0, 60.0]))
    np.testing.assert_allclose(h.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(np.isfinite(h))


def test_gmr_covariance_is_symmetric_positive_definite(fitted: Fitted) -> None:
    np.testing.assert_array_equal(fitted.sigma, np.swapaxes(fitted.sigma, 1, 2))
    assert np.all(np.linalg.eigvalsh(fitted.sigma) > 0)
