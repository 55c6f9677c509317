"""Via-point mean rule: projection equivariance, sign, clamps and the accumulation bound."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from policy import AccumulationBound, PolicyConfig, ViaPointConfig
from policy.viapoints import correction, therapist_via_means, via_covariances


def _rotation(rng: np.random.Generator, d: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((d, d)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _case(rng: np.random.Generator, d: int) -> tuple[np.ndarray, ...]:
    f = rng.standard_normal((4, d))
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    x_e, mu_w, x_r = (0.05 * rng.standard_normal((4, d)) for _ in range(3))
    return f, x_e, mu_w, x_r


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), d=st.sampled_from([2, 3]), study=st.booleans())
def test_projection_rule_is_rotation_equivariant(seed: int, d: int, study: bool) -> None:
    rng = np.random.default_rng(seed)
    cfg = PolicyConfig.study_default().via if study else ViaPointConfig()
    f, x_e, mu_w, x_r = _case(rng, d)
    rot = _rotation(rng, d)
    plain = therapist_via_means(f, x_e, mu_w, x_r, cfg)
    rotated = therapist_via_means(f @ rot.T, x_e @ rot.T, mu_w @ rot.T, x_r @ rot.T, cfg)
    np.testing.assert_allclose(rotated, plain @ rot.T, rtol=0, atol=1e-12)


def test_elementwise_rule_is_not_equivariant_and_discards_the_error_sign() -> None:
    error = np.array([[-0.02, -0.01]])
    direction = error / np.linalg.norm(error)
    elementwise = correction(error, direction, 1.0, "elementwise")
    assert np.all(elementwise > 0)  # e_i^2 / ||e||: always toward +x, +y
    np.testing.assert_allclose(correction(error, direction, 1.0, "project"), error, atol=1e-15)
    rot = _rotation(np.random.default_rng(0), 2)
    turned = correction(error @ rot.T, direction @ rot.T, 1.0, "elementwise")
    assert np.linalg.norm(turned - elementwise @ rot.T) > 1e-3


def test_projection_keeps_only_the_error_along_the_push() -> None:
    error = np.array([[0.03, 0.04]])
    delta = correction(error, np.array([[1.0, 0.0]]), 0.5, "project")
    np.testing.assert_allclose(delta, [[0.015, 0.0]])
    np.testing.assert_allclose(correction(error, np.array([[1.0, 0.0]]), 1.0, "full"), error)


def test_paper_rule_adds_the_correction_to_the_current_reference() -> None:
    f = np.array([[0.0, 1.0]])
    x_e, mu_w, x_r = np.array([[0.5, 0.1]]), np.array([[0.5, 0.07]]), np.array([[0.5, 0.12]])
    mean = therapist_via_means(f, x_e, mu_w, x_r, ViaPointConfig())
    np.testing.assert_allclose(mean, x_r + np.array([[0.0, 0.03]]), atol=1e-15)


def test_shift_clamp_carry_gain_and_offset_cap_bound_the_via_mean() -> None:
    f = np.array([[0.0, 1.0]])
    x_e, mu_w, x_r = np.array([[0.5, 0.0]]), np.array([[0.5, -0.1]]), np.array([[0.5, 0.04]])
    clamp = ViaPointConfig(max_shift=0.05)
    np.testing.assert_allclose(therapist_via_means(f, x_e, mu_w, x_r, clamp), [[0.5, 0.09]])
    leak = ViaPointConfig(max_shift=0.05, accumulation=AccumulationBound(carry_gain=0.5))
    np.testing.assert_allclose(therapist_via_means(f, x_e, mu_w, x_r, leak), [[0.5, 0.07]])
    cap = ViaPointConfig(max_shift=0.05, accumulation=AccumulationBound(max_offset=0.06))
    np.testing.assert_allclose(therapist_via_means(f, x_e, mu_w, x_r, cap), [[0.5, 0.06]])


def test_covariance_modes() -> None:
    times = np.array([1.0, 2.0])
    sigma = np.array([[[4e-4, 1e-5], [1e-5, 2e-4]]] * 2)
    cfg = ViaPointConfig(cov_scale=1e-3, fixed_var=1e-8)

    def gmr_cov(t: np.ndarray) -> np.ndarray:
        return sigma[: t.size]

    np.testing.assert_allclose(via_covariances(times, "paper", cfg, gmr_cov, None, 2), sigma)
    np.testing.assert_allclose(
        via_covariances(times, "scaled", cfg, gmr_cov, None, 2), 1e-3 * sigma
    )
    np.testing.assert_allclose(
        via_covariances(times, "fixed", cfg, gmr_cov, None, 2)[1], 1e-8 * np.eye(2)
    )
