"""Named configurations and validation messages."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from policy import AccumulationBound, PolicyConfig, PolicyError, ReferenceBounds, ViaPointConfig


def test_study_default_is_the_configuration_that_worked_in_closed_loop() -> None:
    via = PolicyConfig.study_default().via
    assert (via.cov_mode, via.cov_scale, via.direction_mode) == ("scaled", 1e-3, "project")
    assert (via.clear_window, via.endpoint_clear_window) == (0.3, 0.5)
    assert via.accumulation.active
    assert via.accumulation.speed_governed


def test_paper_literal_uses_the_gmr_covariance_without_clearing_or_bounds() -> None:
    cfg = PolicyConfig.paper_literal()
    via = cfg.via
    assert (via.cov_mode, via.endpoint_cov_mode, via.clear_window, via.endpoint_clear_window) == (
        "paper",
        "paper",
        0.0,
        0.0,
    )
    assert not via.accumulation.active
    assert via.max_shift is None
    assert (cfg.kmp.lambda_mean, cfg.kmp.lambda_cov, cfg.kmp.kernel_rho) == (1.0, 60.0, 2.0)
    assert (via.force_threshold, via.delay, via.beta, cfg.n_waypoints, cfg.gmm.n_components) == (
        10.0,
        0.05,
        1.0,
        200,
        10,
    )


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (
            lambda: ViaPointConfig(cov_mode="tiny"),
            "cov_mode is 'tiny'; valid: paper, paper_kmp, scaled, fixed",
        ),
        (lambda: ViaPointConfig(direction_mode="dot"), "valid: project, elementwise, full"),
        (lambda: ViaPointConfig(delay=-0.1), "ViaPointConfig.delay must be >= 0"),
        (lambda: AccumulationBound(carry_gain=1.5), r"carry_gain must be in \[0.0, 1.0\]"),
        (lambda: AccumulationBound(max_speed_ratio=0.5), "max_speed_ratio must be >= 1"),
        (lambda: ReferenceBounds(max_speed=0.0), "ReferenceBounds.max_speed must be > 0"),
        (lambda: PolicyConfig(n_waypoints=1), "PolicyConfig.n_waypoints must be an integer >= 2"),
    ],
)
def test_config_errors_name_the_field_and_the_valid_range(
    build: Callable[[], object], message: str
) -> None:
    with pytest.raises(PolicyError, match=message):
        build()


def test_kernel_rho_can_be_rescaled_for_the_episode_duration() -> None:
    from policy import KMPConfig

    assert KMPConfig().rho_for(20.0) == 2.0
    assert KMPConfig(kernel_rho_ref_duration=10.0).rho_for(20.0) == pytest.approx(0.5)
