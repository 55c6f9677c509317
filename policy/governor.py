"""The speed governor: the new reference scaled, from a valid anchor, to fit every bound.

The new reference is affine in the via-point means (KMP is linear in its database), so it can
be moved exactly along a segment ``anchor + s (new - anchor)`` (:mod:`policy.fit`).  The anchor
is the first valid one of: the *preference* reference (every interior via-point at the
patient's own mean mu_w(t'), i.e. no correction), the *current* reference x_r^i (it was valid
when the episodes ran on it) and the *desired* motion x_e.  s is the largest fraction for
which the reference stays within ``config.bounds`` and below ``max_speed_ratio`` x the task's
peak speed (or the anchor's own peak, if higher, but never above ``bounds.max_speed``).  A
correction is therefore scaled to fit, never thrown away for a bound; only an update with no
valid anchor is left for the validation to reject.  The preference reference can itself break
a bound: a 20-30 N push moves the patient's arm fast, and the patient's mean mu_w inherits
that speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from policy._arrays import interp_rows
from policy.config import PolicyConfig, ReferenceBounds
from policy.data import Reference, TaskSpec
from policy.fit import Fit, blend, fit_fraction, violation
from policy.kmp import KMPDatabase, KMPModel, predict_batch
from policy.reference import desired_velocity, peak_speed, reference_from_desired
from policy.sources import ViaRequests


@dataclass(frozen=True, eq=False)
class Governed:
    """The governed reference and how it was obtained (see the module docstring).

    ``requests`` holds the via means the reference passes near (scaled like the reference).
    """

    reference: Reference
    requests: ViaRequests
    scale: float = 1.0
    fraction: float = 1.0
    anchor: str = "preference"
    fit: Fit = field(default_factory=lambda: Fit(1.0))
    kmp_peak_speed: float = float("nan")  # [m/s] of the KMP mean before any scaling


def govern(
    model: KMPModel,
    cleared: KMPDatabase,
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    requests: ViaRequests,
) -> Governed:
    """The new reference on ``task.t``, scaled to fit the bounds when the governor is on."""
    position, velocity = model.mean_and_velocity(task.t)
    full = Reference(t=task.t, position=position, velocity=velocity)
    governed = _fit(full, model, cleared, task, reference, config, requests)
    return replace(governed, kmp_peak_speed=peak_speed(velocity))


def _fit(
    full: Reference,
    model: KMPModel,
    cleared: KMPDatabase,
    task: TaskSpec,
    reference: Reference,
    config: PolicyConfig,
    requests: ViaRequests,
) -> Governed:
    """``full`` itself when it keeps every bound, else scaled from the first valid anchor."""
    ratio = config.via.accumulation.max_speed_ratio
    if ratio is None:  # governor off (paper-literal): validation alone decides
        return Governed(full, requests)
    ratio_limit = ratio * peak_speed(desired_velocity(task))
    if violation(full, task, _limits(config.bounds, ratio_limit, None)) is None:
        return Governed(full, requests)  # nothing binds: skip the anchors
    deformed = not np.array_equal(requests.means, requests.neutral)
    base = _preference_reference(model, cleared, task, config, requests) if deformed else full
    for name, anchor in _anchors(base, reference, task):
        bounds = _limits(config.bounds, ratio_limit, anchor)
        if violation(anchor, task, bounds) is not None:
            continue
        fit = fit_fraction(anchor, full, task, bounds)
        scaled = blend(anchor, full, fit.fraction)
        if name == "preference":
            return Governed(scaled, requests.scaled(fit.fraction), fit.fraction, 1.0, name, fit)
        vias = requests.toward(anchor.position_at(requests.times), fit.fraction)
        return Governed(scaled, vias, fit.fraction, fit.fraction, name, fit)
    return Governed(full, requests)  # no valid anchor: validation rejects the update


def _limits(
    bounds: ReferenceBounds, ratio_limit: float, anchor: Reference | None
) -> ReferenceBounds:
    """``bounds`` with the governor's speed cap: ratio x the task's peak (or the anchor's own
    peak if higher), never above ``bounds.max_speed``."""
    own = 0.0 if anchor is None else peak_speed(anchor.velocity)
    return replace(bounds, max_speed=min(max(ratio_limit, own), bounds.max_speed))


def _anchors(base: Reference, reference: Reference, task: TaskSpec) -> list[tuple[str, Reference]]:
    """The governor's anchors in order of preference, on ``task.t``."""
    current = Reference(
        t=task.t,
        position=reference.position_at(task.t),
        velocity=interp_rows(task.t, reference.t, reference.velocity),
    )
    return [("preference", base), ("current", current), ("desired", reference_from_desired(task))]


def _preference_reference(
    model: KMPModel,
    cleared: KMPDatabase,
    task: TaskSpec,
    config: PolicyConfig,
    requests: ViaRequests,
) -> Reference:
    """The reference with every via-point at its neutral mean (no correction).

    KMP is linear in the database means, so this is the same model solved for other means.
    """
    base_db = cleared.insert(
        requests.times, requests.neutral, requests.covs, config.kmp.replace_tol
    )
    alpha_base = model.solve_means(base_db.mean)
    pos_b, vel_b = predict_batch(model.database.t, model.rho, [alpha_base], task.t, model.offset)[0]
    return Reference(t=task.t, position=pos_b, velocity=vel_b)
