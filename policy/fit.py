"""Fit a new reference to the safety bounds: the largest step toward it that stays valid.

Every bound of :class:`policy.config.ReferenceBounds` is convex in the reference samples: the
peak speed and the peak acceleration are norms of linear maps of them, the deformation is a
norm of the distance to x_e and the workspace is a box.  Along a segment
``anchor + s (target - anchor)`` whose anchor is valid, the valid s therefore form one interval
[0, s*].  :func:`fit_fraction` returns s* exactly (per sample, a quadratic in s for the norms,
linear for the box), aimed a relative ``MARGIN`` inside each limit so that round-off never
leaves the result a hair above it, and then confirms it with
:func:`policy.reference.validate_reference` itself (bisecting toward the valid anchor in the
unlikely case the confirmation fails), so the returned fraction always gives a valid reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policy._arrays import FloatArray, interp_rows
from policy.config import ReferenceBounds
from policy.data import Reference, TaskSpec
from policy.errors import ReferenceRejected
from policy.reference import validate_reference

MARGIN = 1e-9  # aim this fraction of each limit inside it [-]
_BISECTIONS = 60
_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Fit:
    """How far toward the target a reference may go.

    Attributes
    ----------
    fraction : float
        s* in [0, 1]: ``anchor + s* (target - anchor)`` satisfies every bound.
    limited_by : str or None
        The bound that held s* below 1 (a :class:`ReferenceRejected` bound name such as
        ``"max_speed"``); None when the whole step fits.
    limit : float
        That bound's limit in its unit (NaN when ``limited_by`` is None).
    """

    fraction: float
    limited_by: str | None = None
    limit: float = float("nan")


def violation(reference: Reference, task: TaskSpec, bounds: ReferenceBounds) -> str | None:
    """Name of the first bound ``reference`` violates, or None when it is valid."""
    try:
        validate_reference(reference, task, bounds)
    except ReferenceRejected as exc:
        return exc.bound
    return None


def blend(anchor: Reference, target: Reference, s: float) -> Reference:
    """``anchor + s (target - anchor)`` for position and velocity, on the anchor's times."""
    return Reference(
        t=anchor.t,
        position=anchor.position + s * (target.position - anchor.position),
        velocity=anchor.velocity + s * (target.velocity - anchor.velocity),
    )


def norm_fraction(base: FloatArray, delta: FloatArray, limit: float) -> float:
    """Largest s in [0, 1] with ``||base_t + s delta_t|| <= limit`` for every row t.

    Rows of ``base`` (T, d) must already satisfy the limit (they are treated as on it if they
    do not, so those rows allow no growth along ``delta``).  Exact per row:
    ``||b + s D||^2 <= L^2`` is a quadratic in s that holds at s = 0.
    """
    a = np.einsum("td,td->t", delta, delta)
    b = 2.0 * np.einsum("td,td->t", base, delta)
    c = np.minimum(np.einsum("td,td->t", base, base) - limit * limit, 0.0)
    moving = a > 1e-300
    if not np.any(moving):
        return 1.0
    a, b, c = a[moving], b[moving], c[moving]
    roots = (-b + np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0))) / (2.0 * a)
    return float(np.clip(roots.min(), 0.0, 1.0))


def box_fraction(base: FloatArray, delta: FloatArray, low: float, high: float) -> float:
    """Largest s in [0, 1] with ``low <= base + s delta <= high`` elementwise (base inside)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(delta > 0, (high - base) / delta, np.inf)
        down = np.where(delta < 0, (low - base) / delta, np.inf)
    return float(np.clip(min(up.min(), down.min()), 0.0, 1.0))


def fit_fraction(
    anchor: Reference, target: Reference, task: TaskSpec, bounds: ReferenceBounds
) -> Fit:
    """The largest step from a valid ``anchor`` toward ``target`` that satisfies ``bounds``.

    Parameters
    ----------
    anchor : Reference
        A reference that satisfies ``bounds`` (checked: a ValueError names the bound if not).
    target : Reference
        The reference wanted, on the same times as ``anchor``.
    task : TaskSpec
        The task (its x_e for the deformation bound).
    bounds : ReferenceBounds
        The limits to fit within.
    """
    broken = violation(anchor, task, bounds)
    if broken is not None:
        raise ValueError(f"the anchor reference violates {broken}; fit from a valid reference")
    if not (np.all(np.isfinite(target.position)) and np.all(np.isfinite(target.velocity))):
        return Fit(0.0, "finite position", 0.0)
    candidates = _candidates(anchor, target, task, bounds)
    name, limit, s = min(candidates, key=lambda c: c[2])
    if s >= 1.0:
        return Fit(_confirmed(anchor, target, task, bounds, 1.0))
    return Fit(_confirmed(anchor, target, task, bounds, s), name, limit)


def _candidates(
    anchor: Reference, target: Reference, task: TaskSpec, bounds: ReferenceBounds
) -> list[tuple[str, float, float]]:
    """(bound, limit, s*) for every bound, each aimed ``MARGIN`` inside its limit."""
    inside = 1.0 - MARGIN
    dv = target.velocity - anchor.velocity
    acc_a = np.gradient(anchor.velocity, anchor.t, axis=0)
    acc_d = np.gradient(target.velocity, anchor.t, axis=0) - acc_a
    x_e = interp_rows(anchor.t, task.t, task.x_e)
    dx = target.position - anchor.position
    out = [
        (
            "max_speed",
            bounds.max_speed,
            norm_fraction(anchor.velocity, dv, bounds.max_speed * inside),
        ),
        (
            "max_acceleration",
            bounds.max_acceleration,
            norm_fraction(acc_a, acc_d, bounds.max_acceleration * inside),
        ),
        (
            "max_deformation",
            bounds.max_deformation,
            norm_fraction(anchor.position - x_e, dx, bounds.max_deformation * inside),
        ),
    ]
    for axis in range(anchor.dim):
        low, high = bounds.workspace_low[axis], bounds.workspace_high[axis]
        pad, x, d = MARGIN * (high - low), anchor.position[:, axis], dx[:, axis]
        out.append((f"workspace_low[{_AXES[axis]}]", low, box_fraction(x, d, low + pad, np.inf)))
        out.append(
            (f"workspace_high[{_AXES[axis]}]", high, box_fraction(x, d, -np.inf, high - pad))
        )
    return out


def _confirmed(
    anchor: Reference, target: Reference, task: TaskSpec, bounds: ReferenceBounds, s: float
) -> float:
    """``s`` if the blended reference validates; else the bisected largest valid fraction."""
    if violation(blend(anchor, target, s), task, bounds) is None:
        return s
    lo, hi = 0.0, s
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if violation(blend(anchor, target, mid), task, bounds) is None:
            lo = mid
        else:
            hi = mid
    return lo
