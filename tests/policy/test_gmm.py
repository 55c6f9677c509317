"""GMM fit: exact standardisation, determinism, warm start, clear errors, storage."""

from __future__ import annotations

import numpy as np
import pytest

from policy import GMMConfig, GMMParams, InsufficientDataError, PolicyError, fit_gmm, gmr

from .conftest import Fitted


def test_standardised_fit_is_unit_free_and_mapped_back_exactly(fitted: Fitted) -> None:
    mm = fitted.samples * np.array([1.0, 1000.0, 1000.0])  # positions in millimetres
    params_mm = fit_gmm(mm, GMMConfig())
    mu_mm, sigma_mm = gmr(params_mm, fitted.grid)
    np.testing.assert_allclose(mu_mm / 1000.0, fitted.mu, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sigma_mm / 1e6, fitted.sigma, rtol=1e-6, atol=1e-12)


def test_fit_is_deterministic(fitted: Fitted) -> None:
    again = fit_gmm(fitted.samples, GMMConfig())
    np.testing.assert_array_equal(again.means, fitted.gmm.means)
    np.testing.assert_array_equal(again.covariances, fitted.gmm.covariances)


def test_gmr_mean_follows_the_sample_mean(fitted: Fitted) -> None:
    empirical = fitted.samples[:, 1:].reshape(5, -1, 2).mean(axis=0)
    rms = np.sqrt(np.mean(np.sum((fitted.mu - empirical) ** 2, axis=1)))
    assert rms < 0.006  # [m]; C = 10 smooths the corners of the lagged triangle


def test_warm_start_from_previous_model_converges_to_a_similar_fit(fitted: Fitted) -> None:
    cold = fit_gmm(fitted.samples, GMMConfig(tol=1e-4, max_iter=500))
    warm = fit_gmm(fitted.samples, GMMConfig(tol=1e-4, max_iter=500), previous=cold)
    mu_warm, _ = gmr(warm, fitted.grid)
    mu_cold, _ = gmr(cold, fitted.grid)
    assert warm.n_iter < cold.n_iter
    assert np.max(np.abs(mu_warm - mu_cold)) < 1e-3  # [m]


def test_warm_start_is_ignored_for_an_incompatible_model(fitted: Fitted) -> None:
    other = fit_gmm(fitted.samples, GMMConfig(n_components=4))
    result = fit_gmm(fitted.samples, GMMConfig(), previous=other)
    np.testing.assert_array_equal(result.means, fitted.gmm.means)


def test_fewer_samples_than_components_raises_a_clear_error() -> None:
    samples = np.column_stack([np.linspace(0, 1, 6), np.zeros((6, 2))])
    with pytest.raises(InsufficientDataError, match="at least n_components = 10 samples, got 6"):
        fit_gmm(samples, GMMConfig())


def test_wrong_sample_shape_names_the_expected_shape() -> None:
    with pytest.raises(PolicyError, match=r"\(n_samples, 1 \+ d\)"):
        fit_gmm(np.zeros(30), GMMConfig())


def test_params_dict_round_trip(fitted: Fitted) -> None:
    back = GMMParams.from_dict(fitted.gmm.to_dict())
    np.testing.assert_array_equal(back.covariances, fitted.gmm.covariances)
    assert (back.n_iter, back.converged) == (fitted.gmm.n_iter, fitted.gmm.converged)


def test_config_errors_name_the_field_and_range() -> None:
    with pytest.raises(PolicyError, match=r"GMMConfig.n_components must be an integer >= 1"):
        GMMConfig(n_components=0)
    with pytest.raises(PolicyError, match=r"GMMConfig.tol must be > 0"):
        GMMConfig(tol=-1.0)


def test_warm_start_falls_back_to_time_bins_when_the_motion_changed_too_much(
    fitted: Fitted,
) -> None:
    moved = fitted.samples + np.array([0.0, 0.08, -0.05])  # the patient now moves 9 cm away
    stale = fit_gmm(moved, GMMConfig())
    result = fit_gmm(fitted.samples, GMMConfig(), previous=stale)
    np.testing.assert_array_equal(result.means, fitted.gmm.means)  # = the cold fit


def test_mean_log_likelihood_matches_scipy(fitted: Fitted) -> None:
    from scipy.stats import multivariate_normal

    from policy.gmm import mean_log_likelihood

    p = fitted.gmm
    dens = sum(
        w * multivariate_normal(m, c).pdf(fitted.samples)
        for w, m, c in zip(p.weights, p.means, p.covariances, strict=True)
    )
    expected = np.mean(np.log(dens))
    got = mean_log_likelihood(fitted.samples, p.weights, p.means, p.covariances)
    assert got == pytest.approx(expected, rel=1e-10)
