"""The update seam: shapes, determinism, via sources, errors, and the paper-literal variant."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from policy import (
    AccumulationBound,
    Demonstration,
    InsufficientDataError,
    PolicyConfig,
    PolicyError,
    PolicyUpdate,
    TaskSpec,
    gmr,
    reference_from_desired,
    update_policy,
)
from policy.synthetic import ToyTherapist, toy_demonstrations


def _update(
    task: TaskSpec, demos: list[Demonstration], config: PolicyConfig, **kw: Any
) -> PolicyUpdate:
    return update_policy(demos, task, reference_from_desired(task), config, **kw)


def _interior(update: PolicyUpdate) -> list:
    return [v for v in update.via_points if v.source in ("therapist", "skill")]


def test_update_returns_every_product_with_documented_shapes(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    up = _update(triangle, noisy_triangles, PolicyConfig.study_default())
    assert up.grid.shape == (200,)
    assert up.mu_w.shape == (200, 2)
    assert up.sigma_w.shape == (200, 2, 2)
    assert up.kmp_cov.shape == (200, 2, 2)
    assert up.reference.position.shape == triangle.x_e.shape
    np.testing.assert_array_equal(up.reference.t, triangle.t)
    assert [v.source for v in up.via_points] == ["start", "therapist", "therapist", "end"]
    assert up.skill_sample.state.shape == (400,)
    assert up.skill_sample.target.shape == (6,)
    assert up.skill_sample.mask.tolist() == [True, True]
    assert up.diagnostics.n_force_events == 10
    assert up.diagnostics.gmm_converged
    assert np.all(np.linalg.eigvalsh(up.kmp_cov) > 0)


def test_reference_passes_through_the_therapist_via_points(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    up = _update(triangle, noisy_triangles, PolicyConfig.study_default())
    for via in up.via_points:
        assert np.linalg.norm(up.reference.position_at(np.array([via.t]))[0] - via.x) < 1e-3


def test_same_seed_gives_a_bit_identical_update(triangle: TaskSpec) -> None:
    ref = reference_from_desired(triangle)

    def run() -> PolicyUpdate:
        demos = toy_demonstrations(
            triangle, ref, np.random.default_rng(11), 5, therapist=ToyTherapist()
        )
        return update_policy(demos, triangle, ref, PolicyConfig.study_default())

    a, b = run(), run()
    for name in ("mu_w", "sigma_w", "kmp_cov"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.reference.position, b.reference.position)
    np.testing.assert_array_equal(a.reference.velocity, b.reference.velocity)
    assert [v.to_dict() for v in a.via_points] == [v.to_dict() for v in b.via_points]


def test_via_source_none_keeps_only_the_start_and_end_points(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    up = _update(triangle, noisy_triangles, PolicyConfig.study_default(), via_source="none")
    assert [v.source for v in up.via_points] == ["start", "end"]
    np.testing.assert_allclose(up.via_points[0].x, triangle.x_e[0])
    assert up.skill_sample.mask.tolist() == [False, False]
    assert np.all(np.isnan(up.skill_sample.target))


def test_paper_literal_via_points_pull_weakly(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    literal = _update(triangle, noisy_triangles, PolicyConfig.paper_literal())
    study = _update(triangle, noisy_triangles, PolicyConfig.study_default())

    def residual(up: PolicyUpdate) -> float:
        return max(
            float(np.linalg.norm(up.reference.position_at(np.array([v.t]))[0] - v.x))
            for v in _interior(up)
        )

    assert residual(literal) > 5 * residual(study)
    np.testing.assert_allclose(_interior(literal)[0].cov, literal.via_points[1].cov)


def test_speed_governor_scales_the_deformation(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    base = PolicyConfig.study_default()
    tight = AccumulationBound(carry_gain=1.0, max_offset=None, max_speed_ratio=1.0)
    config = dataclasses.replace(base, via=dataclasses.replace(base.via, accumulation=tight))
    free = dataclasses.replace(
        base, via=dataclasses.replace(base.via, accumulation=AccumulationBound())
    )
    governed, ungoverned = (
        _update(triangle, noisy_triangles, config),
        _update(triangle, noisy_triangles, free),
    )
    assert 0.0 <= governed.diagnostics.deformation_scale < 1.0
    assert (
        governed.diagnostics.reference_check.peak_speed
        < ungoverned.diagnostics.reference_check.peak_speed
    )
    # the peak speed the KMP asked for is reported before the governor scaled it
    assert governed.diagnostics.kmp_peak_speed == pytest.approx(
        ungoverned.diagnostics.reference_check.peak_speed, rel=1e-9
    )
    assert governed.diagnostics.kmp_peak_speed > governed.diagnostics.reference_check.peak_speed
    assert ungoverned.diagnostics.deformation_scale == 1.0
    scale = governed.diagnostics.deformation_scale
    for g, u in zip(_interior(governed), _interior(ungoverned), strict=True):
        neutral = gmr(governed.gmm, np.array([g.t]))[0][0]  # mu_w(t'): no deformation
        np.testing.assert_allclose(g.x, neutral + scale * (u.x - neutral), atol=1e-12)


def test_update_errors_say_what_would_have_worked(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    cfg = PolicyConfig.study_default()
    with pytest.raises(PolicyError, match="via_source='skill' needs skill_model"):
        _update(triangle, noisy_triangles, cfg, via_source="skill")
    with pytest.raises(PolicyError, match="via_source is 'forces'; valid: therapist, skill, none"):
        _update(triangle, noisy_triangles, cfg, via_source="forces")
    flat = Demonstration(
        t=triangle.t, x=np.zeros((triangle.t.size, 3)), f_therapist=np.zeros((triangle.t.size, 3))
    )
    with pytest.raises(PolicyError, match="do not have the task's d = 2"):
        _update(triangle, [flat], cfg)
    short = Demonstration(
        t=triangle.t[:4000], x=triangle.x_e[:4000], f_therapist=np.zeros((4000, 2))
    )
    with pytest.raises(PolicyError, match=r"covers \[0.000, 3.999\] s but the grid needs"):
        _update(triangle, [short], cfg)
    with pytest.raises(InsufficientDataError, match="at least n_components = 10 samples, got 8"):
        _update(triangle, noisy_triangles[:1], dataclasses.replace(cfg, n_waypoints=8))
    with pytest.raises(PolicyError, match=r"Demonstration.f_therapist must have shape \(T, d\)"):
        Demonstration(t=triangle.t, x=triangle.x_e, f_therapist=np.zeros((10, 2)))


def test_update_works_for_a_three_dimensional_task_with_z_held() -> None:
    from policy.synthetic import polygon_task

    task = polygon_task([(0.40, -0.15, 0.45), (0.65, 0.0, 0.45), (0.40, 0.15, 0.45)], rate=200.0)
    ref = reference_from_desired(task)
    demos = toy_demonstrations(task, ref, np.random.default_rng(2), 3, therapist=ToyTherapist())
    up = update_policy(demos, task, ref, PolicyConfig.study_default())
    assert up.reference.position.shape == (task.t.size, 3)
    assert np.ptp(up.reference.position[:, 2]) < 0.01  # z stays put (up to the toy noise)
    assert up.skill_sample.target.shape == (8,)


def test_update_serializes_to_plain_data(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    import json

    up = _update(triangle, noisy_triangles, PolicyConfig.study_default())
    data = json.loads(json.dumps(up.to_dict()))
    assert len(data["via_points"]) == 4
    assert data["diagnostics"]["reference_check"]["peak_speed"] > 0
    assert "reference" not in data


def test_paper_kmp_covariance_mode_uses_the_prior_kmp_covariance(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    from policy import KMPDatabase, fit_kmp

    base = PolicyConfig.study_default()
    cfg = dataclasses.replace(base, via=dataclasses.replace(base.via, cov_mode="paper_kmp"))
    up = _update(triangle, noisy_triangles, cfg)
    prior = fit_kmp(KMPDatabase(up.grid, up.mu_w, up.sigma_w), cfg.kmp, triangle.duration)
    via = _interior(up)[0]
    # the same matrix up to BLAS rounding (2e-12 relative was seen on another CPU); a
    # different covariance rule differs in the first digits
    np.testing.assert_allclose(via.cov, prior.covariance(np.array([via.t]))[0], rtol=1e-9)


def test_a_rejected_reference_still_carries_the_preference_model_and_skill_row(
    triangle: TaskSpec, noisy_triangles: list[Demonstration]
) -> None:
    """The caller falls back to its previous reference but keeps what the update learned."""
    from policy import ReferenceRejected
    from policy.config import ReferenceBounds

    config = PolicyConfig.study_default()
    strict = dataclasses.replace(config, bounds=ReferenceBounds(max_speed=0.05))
    with pytest.raises(ReferenceRejected, match="max_speed") as info:
        _update(triangle, noisy_triangles, strict)
    partial = info.value.update
    assert isinstance(partial, PolicyUpdate)
    full = _update(triangle, noisy_triangles, config)
    np.testing.assert_array_equal(partial.mu_w, full.mu_w)
    np.testing.assert_array_equal(partial.skill_sample.state, full.skill_sample.state)
