"""Reference trajectories for the patient-side controller: iteration 0 and validation.

``validate_reference`` is the last gate before a reference reaches the controller: it checks
that the samples are finite, inside the workspace box, below the speed and acceleration bounds
and not farther than ``max_deformation`` from the desired motion, and raises
:class:`policy.errors.ReferenceRejected` naming the failed bound, the value found and the limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policy._arrays import FloatArray, interp_rows
from policy.config import ReferenceBounds
from policy.data import Reference, TaskSpec
from policy.errors import PolicyError, ReferenceRejected

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class ReferenceCheck:
    """Worst values of a reference that passed validation.

    Attributes
    ----------
    peak_speed : float
        [m/s]
    peak_acceleration : float
        [m/s^2]
    max_deformation : float
        Largest distance from x_e [m].
    """

    peak_speed: float
    peak_acceleration: float
    max_deformation: float


def desired_velocity(task: TaskSpec) -> FloatArray:
    """dx_e/dt by second-order finite differences, (T, d) [m/s]."""
    return np.gradient(task.x_e, task.t, axis=0, edge_order=2)


def reference_from_desired(task: TaskSpec) -> Reference:
    """Iteration-0 reference: the desired motion x_e and its velocity on the task's time base."""
    return Reference(t=task.t, position=task.x_e, velocity=desired_velocity(task))


def peak_speed(velocity: FloatArray) -> float:
    """Largest norm of the rows of ``velocity`` (T, d) [m/s]."""
    return float(np.max(np.linalg.norm(velocity, axis=1)))


def validate_reference(
    reference: Reference, task: TaskSpec, bounds: ReferenceBounds
) -> ReferenceCheck:
    """Check a reference against ``bounds``; raise :class:`ReferenceRejected` if any fails.

    Returns
    -------
    ReferenceCheck
        The worst values found (all within bounds).
    """
    d = reference.dim
    if d != task.dim:
        raise PolicyError(f"reference has d = {d} axes but the task has d = {task.dim}")
    if len(bounds.workspace_low) < d:
        raise PolicyError(
            f"ReferenceBounds.workspace_low/high have {len(bounds.workspace_low)} axes; the "
            f"reference needs {d}"
        )
    for name, arr in (("position", reference.position), ("velocity", reference.velocity)):
        if not np.all(np.isfinite(arr)):
            raise ReferenceRejected(f"finite {name}", float("nan"), 0.0, "NaN or inf samples")
    _check_workspace(reference.position, bounds)
    speed = peak_speed(reference.velocity)
    _check("max_speed", speed, bounds.max_speed, "m/s")
    accel = np.gradient(reference.velocity, reference.t, axis=0)
    peak_acc = float(np.max(np.linalg.norm(accel, axis=1)))
    _check("max_acceleration", peak_acc, bounds.max_acceleration, "m/s^2")
    x_e = interp_rows(reference.t, task.t, task.x_e)
    deformation = float(np.max(np.linalg.norm(reference.position - x_e, axis=1)))
    _check("max_deformation", deformation, bounds.max_deformation, "m from x_e")
    return ReferenceCheck(speed, peak_acc, deformation)


def _check(bound: str, value: float, limit: float, unit: str) -> None:
    if not value <= limit:
        raise ReferenceRejected(bound, value, limit, unit)


def _check_workspace(position: FloatArray, bounds: ReferenceBounds) -> None:
    d = position.shape[1]
    low = np.asarray(bounds.workspace_low[:d])
    high = np.asarray(bounds.workspace_high[:d])
    for a in range(d):
        lo, hi = float(position[:, a].min()), float(position[:, a].max())
        if lo < low[a]:
            raise ReferenceRejected(f"workspace_low[{_AXES[a]}]", lo, float(low[a]), "m")
        if hi > high[a]:
            raise ReferenceRejected(f"workspace_high[{_AXES[a]}]", hi, float(high[a]), "m")
