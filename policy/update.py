"""The policy update between two therapy iterations (Algorithm 1, one pass).

``update_policy`` is the one call the therapy loop makes after the J episodes of iteration i:

1. resample the J most recent patient trajectories onto the N-grid; GMM (warm-started from the
   previous iteration's model if given) and GMR -> mu_w, Sigma_w;  D_P = {t_n, mu_w, Sigma_w};
2. interior via-points from the therapist forces (``via_source='therapist'``), from the skill
   model (``'skill'``) or none (``'none'``), plus start/end via-points at x_e(0), x_e(dT);
3. clear prior points near the via-points (``clear_window``, ``endpoint_clear_window``), insert
   the via-points: D_U = D_P u D_T;
4. KMP mean and analytic velocity on the task's time base (1 kHz), with the speed governor of
   :class:`policy.config.AccumulationBound`; KMP covariance on the N-grid;
5. validate the reference (``policy.reference.validate_reference``);
6. the skill-dataset row (s_i, slot targets, mask).

No random numbers are drawn: the same inputs give bit-identical outputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from policy._arrays import FloatArray, interp_rows
from policy._threads import single_blas_thread
from policy.config import PolicyConfig
from policy.data import Demonstration, Reference, TaskSpec, ViaPoint, ViaSource
from policy.errors import PolicyError
from policy.events import detect_force_events, merge_events
from policy.gmm import GMMParams, fit_gmm
from policy.gmr import gmr
from policy.kmp import KMPDatabase, KMPModel, fit_kmp, predict_batch
from policy.reference import (
    ReferenceCheck,
    desired_velocity,
    governor_scale,
    peak_speed,
    validate_reference,
)
from policy.resample import joint_samples, resample_demonstrations, time_grid
from policy.skill import SkillModel
from policy.slots import SkillSample, skill_sample
from policy.viapoints import CovarianceAt, clamp_norm, therapist_via_means, via_covariances

ViaMode = Literal["therapist", "skill", "none"]
VIA_MODES = ("therapist", "skill", "none")


@dataclass(frozen=True)
class UpdateDiagnostics:
    """Numbers worth logging about one update.

    Attributes
    ----------
    n_force_events : int
        Raw therapist events over the J episodes (before merging).
    n_interior_via_points : int
        Therapist or skill via-points inserted.
    deformation_scale : float
        Speed-governor factor s in [0, 1] applied to the interior via offsets (1 = none).
    gmm_iterations : int
        EM iterations.
    gmm_converged : bool
        Whether EM met its tolerance.
    kmp_points : int
        M, points in D_U.
    kmp_jitter : float
        Cholesky jitter needed [m^2] (0 when none).
    reference_check : ReferenceCheck
        Peak speed, acceleration and deformation of the new reference.
    """

    n_force_events: int
    n_interior_via_points: int
    deformation_scale: float
    gmm_iterations: int
    gmm_converged: bool
    kmp_points: int
    kmp_jitter: float
    reference_check: ReferenceCheck


@dataclass(frozen=True, eq=False)
class PolicyUpdate:
    """Result of :func:`update_policy`.

    Attributes
    ----------
    grid : ndarray, shape (N,)
        Waypoint times [s].
    mu_w : ndarray, shape (N, d)
        Patient GMR mean (the paper's mean waypoints) [m].
    sigma_w : ndarray, shape (N, d, d)
        GMR covariance [m^2].
    gmm : GMMParams
        The fitted mixture (pass as ``previous_gmm`` next time; ``to_dict`` for storage).
    via_points : tuple of ViaPoint
        D_T: interior via-points (final, after bounding) and the start/end points, by time.
    reference : Reference
        x_r^{i+1} on the task's time base, validated.
    kmp_cov : ndarray, shape (N, d, d)
        KMP covariance of the new reference on the grid [m^2].
    skill_sample : SkillSample
        s_i and the slot target row + mask for the skill dataset.
    diagnostics : UpdateDiagnostics
        Counts, governor factor, EM and KMP details.
    """

    grid: FloatArray
    mu_w: FloatArray
    sigma_w: FloatArray
    gmm: GMMParams
    via_points: tuple[ViaPoint, ...]
    reference: Reference
    kmp_cov: FloatArray
    skill_sample: SkillSample
    diagnostics: UpdateDiagnostics


@dataclass(frozen=True, eq=False)
class _Interior:
    """Interior via-point requests: times (L,), means (L, d), neutral means mu_w(t') (L, d)."""

    times: FloatArray
    means: FloatArray
    neutral: FloatArray
    source: Literal["therapist", "skill"]
    n_events: int


def update_policy(
    demos: Sequence[Demonstration],
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    *,
    previous_gmm: GMMParams | None = None,
    via_source: ViaMode = "therapist",
    skill_model: SkillModel | None = None,
) -> PolicyUpdate:
    """Compute the next iteration's reference from this iteration's episodes.

    Parameters
    ----------
    demos : sequence of Demonstration
        Episodes of iteration i (the last ``config.n_recent`` are used), patient positions [m]
        and therapist forces [N] in the task axes.
    task : TaskSpec
        Desired motion x_e on the episode time base (1 kHz) and its interior key points.
    reference : Reference
        x_r^i, the reference the episodes ran on (iteration 0: ``reference_from_desired``).
    config : PolicyConfig
        ``PolicyConfig.study_default()`` or ``PolicyConfig.paper_literal()`` or a variant.
    previous_gmm : GMMParams, optional
        Last iteration's ``update.gmm`` for the warm start.
    via_source : {'therapist', 'skill', 'none'}
        Where interior via-points come from; 'none' keeps only start/end (preference only).
    skill_model : SkillModel, optional
        Required for ``via_source='skill'``.

    Raises
    ------
    PolicyError
        Bad shapes, too little data, or inconsistent arguments.
    ReferenceRejected
        If the new reference violates ``config.bounds``.
    """
    _check_inputs(demos, task, reference, via_source, skill_model)
    with single_blas_thread():
        grid = time_grid(task.duration, config.n_waypoints)
        recent = list(demos)[-config.n_recent :]
        positions = resample_demonstrations(recent, grid)
        gmm = fit_gmm(joint_samples(grid, positions), config.gmm, previous_gmm)
        mu_w, sigma_w = gmr(gmm, grid)
        prior = KMPDatabase(t=grid, mean=mu_w, cov=sigma_w)
        interior = _interior(
            recent, task, reference, config, gmm, grid, mu_w, via_source, skill_model
        )
        return _finish(task, reference, config, gmm, grid, mu_w, sigma_w, prior, interior)


def _check_inputs(
    demos: Sequence[Demonstration],
    task: TaskSpec,
    reference: Reference,
    via_source: str,
    skill_model: SkillModel | None,
) -> None:
    if via_source not in VIA_MODES:
        raise PolicyError(f"via_source is {via_source!r}; valid: {', '.join(VIA_MODES)}")
    if via_source == "skill" and skill_model is None:
        raise PolicyError("via_source='skill' needs skill_model (a fitted SkillModel)")
    if skill_model is not None and skill_model.dim != task.dim:
        raise PolicyError(f"skill_model has d = {skill_model.dim}, the task has d = {task.dim}")
    bad = [j for j, demo in enumerate(demos) if demo.dim != task.dim]
    if bad:
        raise PolicyError(f"demonstrations {bad} do not have the task's d = {task.dim} axes")
    if reference.dim != task.dim:
        raise PolicyError(f"reference has d = {reference.dim} axes, the task has d = {task.dim}")


def _gmr_cov(gmm: GMMParams) -> CovarianceAt:
    return lambda times: gmr(gmm, times)[1]


def _prior_kmp_cov(prior: KMPDatabase, config: PolicyConfig, duration: float) -> CovarianceAt:
    """Covariance of the KMP over the prior points only; fitted on first use, then reused."""
    fitted: list[KMPModel] = []

    def cov_at(times: FloatArray) -> FloatArray:
        if not fitted:
            fitted.append(fit_kmp(prior, config.kmp, duration))
        return fitted[0].covariance(times)

    return cov_at


def _interior(
    demos: Sequence[Demonstration],
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    gmm: GMMParams,
    grid: FloatArray,
    mu_w: FloatArray,
    via_source: str,
    skill_model: SkillModel | None,
) -> _Interior | None:
    if via_source == "therapist":
        return _therapist_interior(demos, task, reference, config, gmm)
    if via_source == "skill":
        assert skill_model is not None
        return _skill_interior(skill_model, task, reference, config, gmm, grid, mu_w)
    return None


def _therapist_interior(
    demos: Sequence[Demonstration],
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    gmm: GMMParams,
) -> _Interior | None:
    via = config.via
    events = [
        event
        for demo in demos
        for event in detect_force_events(
            demo.t,
            demo.f_therapist,
            via.force_threshold,
            via.min_gap,
            via.lowpass_hz,
            via.direction_window,
        )
    ]
    merged = merge_events(events, via.merge_window)
    times = np.array([e.t_v + via.delay for e in merged])
    inside = (times > config.kmp.replace_tol) & (times < task.duration - config.kmp.replace_tol)
    if not np.any(inside):
        return None
    times = times[inside]
    directions = np.array([e.direction for e in merged])[inside]
    x_e, mu = task.desired_at(times), gmr(gmm, times)[0]
    means = therapist_via_means(directions, x_e, mu, reference.position_at(times), via)
    return _Interior(times, means, mu, "therapist", len(events))


def _skill_interior(
    model: SkillModel,
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    gmm: GMMParams,
    grid: FloatArray,
    mu_w: FloatArray,
) -> _Interior | None:
    state = (mu_w - interp_rows(grid, task.t, task.x_e)).ravel()
    predicted = model.predict_via_points(state, task, reference)
    if not predicted:
        return None
    times = np.array([v.t for v in predicted])
    x_e = task.desired_at(times)
    offsets = clamp_norm(
        np.array([v.x for v in predicted]) - x_e, config.via.accumulation.max_offset
    )
    return _Interior(times, x_e + offsets, gmr(gmm, times)[0], "skill", 0)


def _finish(
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    gmm: GMMParams,
    grid: FloatArray,
    mu_w: FloatArray,
    sigma_w: FloatArray,
    prior: KMPDatabase,
    interior: _Interior | None,
) -> PolicyUpdate:
    via_cfg, d = config.via, task.dim
    kmp_cov = _prior_kmp_cov(prior, config, task.duration)
    ends = np.array([0.0, task.duration])
    end_covs = via_covariances(ends, via_cfg.endpoint_cov_mode, via_cfg, _gmr_cov(gmm), kmp_cov, d)
    times, means, neutral = ends, task.desired_at(ends), task.desired_at(ends)
    covs = end_covs
    sources: list[ViaSource] = ["start", "end"]
    if interior is not None:
        cov_i = via_covariances(
            interior.times, via_cfg.cov_mode, via_cfg, _gmr_cov(gmm), kmp_cov, d
        )
        times = np.concatenate([times, interior.times])
        means = np.vstack([means, interior.means])
        neutral = np.vstack([neutral, interior.neutral])
        covs = np.concatenate([covs, cov_i])
        sources += [interior.source] * interior.times.size
    cleared = prior.remove_within(_clear_intervals(task.duration, interior, config))
    model = fit_kmp(
        cleared.insert(times, means, covs, config.kmp.replace_tol), config.kmp, task.duration
    )
    position, velocity, scale = _sample(model, cleared, task, config, times, means, neutral, covs)
    new_reference = Reference(t=task.t, position=position, velocity=velocity)
    check = validate_reference(new_reference, task, config.bounds)
    final_means = neutral + scale * (means - neutral)
    vias = _via_points(times, final_means, covs, sources)
    n_interior = 0 if interior is None else interior.times.size
    diagnostics = UpdateDiagnostics(
        n_force_events=0 if interior is None else interior.n_events,
        n_interior_via_points=n_interior,
        deformation_scale=scale,
        gmm_iterations=gmm.n_iter,
        gmm_converged=gmm.converged,
        kmp_points=model.database.size,
        kmp_jitter=model.jitter,
        reference_check=check,
    )
    return PolicyUpdate(
        grid=grid,
        mu_w=mu_w,
        sigma_w=sigma_w,
        gmm=gmm,
        via_points=vias,
        reference=new_reference,
        kmp_cov=model.covariance(grid),
        skill_sample=skill_sample(vias, task, grid, mu_w, reference, config.pls),
        diagnostics=diagnostics,
    )


def _clear_intervals(
    duration: float, interior: _Interior | None, config: PolicyConfig
) -> list[tuple[float, float]]:
    via = config.via
    intervals: list[tuple[float, float]] = []
    if via.endpoint_clear_window > 0:
        intervals += [
            (0.0, via.endpoint_clear_window),
            (duration - via.endpoint_clear_window, duration),
        ]
    if interior is not None and via.clear_window > 0:
        intervals += [(t - via.clear_window, t + via.clear_window) for t in interior.times]
    return intervals


def _sample(
    model: KMPModel,
    cleared: KMPDatabase,
    task: TaskSpec,
    config: PolicyConfig,
    times: FloatArray,
    means: FloatArray,
    neutral: FloatArray,
    covs: FloatArray,
) -> tuple[FloatArray, FloatArray, float]:
    """Reference position/velocity on ``task.t`` and the governor scale s."""
    ratio = config.via.accumulation.max_speed_ratio
    if ratio is None or np.allclose(means, neutral):
        position, velocity = model.mean_and_velocity(task.t)
        return position, velocity, 1.0
    base_db = cleared.insert(times, neutral, covs, config.kmp.replace_tol)
    alpha_base = model.solve_means(base_db.mean)
    (pos_f, vel_f), (pos_b, vel_b) = predict_batch(
        model.database.t, model.rho, [model.alpha, alpha_base], task.t, model.offset
    )
    limit = ratio * peak_speed(desired_velocity(task))
    scale = governor_scale(vel_b, vel_f, limit)
    if scale >= 1.0:
        return pos_f, vel_f, 1.0
    return pos_b + scale * (pos_f - pos_b), vel_b + scale * (vel_f - vel_b), scale


def _via_points(
    times: FloatArray, means: FloatArray, covs: FloatArray, sources: list[ViaSource]
) -> tuple[ViaPoint, ...]:
    order = np.argsort(times, kind="stable")
    return tuple(
        ViaPoint(t=float(times[k]), x=means[k], cov=covs[k], source=sources[k]) for k in order
    )
