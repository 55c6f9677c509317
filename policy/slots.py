"""Fixed-length PLS targets: one slot per interior key point (the paper's L via-points minus the
two deterministic ends, so the target has a fixed length K (1 + d) whether or not the therapist
pushed at every corner).

Slot k (key time tau_k) holds (t' - tau_k, v) with v, per ``PLSConfig.target``:

* 'absolute'  v = x_v                (the paper's via-point position; default)
* 'rel_mean'  v = x_v - mu_w(t')     (relative to the patient's mean; also worked)
* 'increment' v = x_v - x_r(t')      (the ILC step; under-corrected a more impaired Stage-2
  patient in the feasibility run because it learns "larger drift -> smaller step",
  docs/decisions.md §3.6)

Each interior via-point goes to the nearest key point within the slot window (default
dT / (2 (K + 1)), half a segment of the closed polygon); if two land in one slot the one closer
in time wins.  Empty slots are marked missing (mask False, NaN in the row) and are imputed by
the skill model, never zero-filled.  mu_w(t') is read from the grid by linear interpolation, the
same way at fit and at prediction, so the representations invert exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from policy._arrays import BoolArray, FloatArray, frozen_array, interp_rows
from policy.config import PLSConfig
from policy.data import Reference, TaskSpec, ViaPoint
from policy.errors import PolicyError


@dataclass(frozen=True, eq=False)
class SkillSample:
    """One row of the skill dataset D_T.

    Attributes
    ----------
    state : ndarray, shape (N * d,)
        s_i = vec(mu_w^i - chi_e), point-major [m].
    target : ndarray, shape (K * (1 + d),)
        Per slot [t' - tau_k [s], v [m]]; NaN where the slot is missing.
    mask : ndarray, shape (K,)
        True where the slot holds a via-point.
    """

    state: FloatArray
    target: FloatArray
    mask: BoolArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", frozen_array("SkillSample.state", self.state, 1))
        target = frozen_array("SkillSample.target", self.target, 1, allow_nan=True)
        object.__setattr__(self, "target", target)
        mask = np.array(self.mask, dtype=bool)
        mask.setflags(write=False)
        object.__setattr__(self, "mask", mask)
        if mask.size == 0 or target.size % mask.size:
            raise PolicyError(
                f"SkillSample.target has {target.size} entries, not K * (1 + d) for K = {mask.size}"
            )

    def to_dict(self) -> dict[str, list[float | None] | list[bool]]:
        """Plain-data form (NaN as None)."""
        target = [None if np.isnan(v) else float(v) for v in self.target]
        return {"state": self.state.tolist(), "target": target, "mask": self.mask.tolist()}


def slot_window(task: TaskSpec, config: PLSConfig) -> float:
    """Half-width [s] of the slot assignment window."""
    if config.slot_window is not None:
        return config.slot_window
    return task.duration / (2.0 * (task.key_times.size + 1))


def assign_slots(
    via_points: Sequence[ViaPoint], task: TaskSpec, window: float
) -> list[ViaPoint | None]:
    """The interior via-point of each slot (or None), nearest key time within ``window`` [s]."""
    slots: list[ViaPoint | None] = [None] * task.key_times.size
    for via in via_points:
        if via.source not in ("therapist", "skill"):
            continue
        gaps = np.abs(task.key_times - via.t)
        k = int(np.argmin(gaps))
        current = slots[k]
        if gaps[k] <= window and (current is None or gaps[k] < abs(task.key_times[k] - current.t)):
            slots[k] = via
    return slots


def mean_from_state(state: FloatArray, grid: FloatArray, task: TaskSpec) -> FloatArray:
    """mu_w on the grid (N, d) [m] recovered from s = vec(mu_w - chi_e)."""
    return state.reshape(grid.size, task.dim) + interp_rows(grid, task.t, task.x_e)


def slot_baseline(
    target: str, times: FloatArray, mu_w: FloatArray, grid: FloatArray, reference: Reference
) -> FloatArray:
    """What is subtracted from x_v for ``target`` at ``times`` (L,): zeros, mu_w or x_r, (L, d)."""
    if target == "absolute":
        return np.zeros((times.size, mu_w.shape[1]))
    if target == "rel_mean":
        return interp_rows(times, grid, mu_w)
    return reference.position_at(times)


def skill_sample(
    via_points: Sequence[ViaPoint],
    task: TaskSpec,
    grid: FloatArray,
    mu_w: FloatArray,
    reference: Reference,
    config: PLSConfig,
) -> SkillSample:
    """The skill-dataset row of one iteration.

    Parameters
    ----------
    via_points : sequence of ViaPoint
        The iteration's via-points (start/end are ignored).
    task : TaskSpec
        Desired motion and key points.
    grid : ndarray, shape (N,)
        Waypoint times [s].
    mu_w : ndarray, shape (N, d)
        Patient GMR mean on the grid [m].
    reference : Reference
        The reference x_r^i the iteration ran on.
    config : PLSConfig
        Target representation and slot window.
    """
    state = (mu_w - interp_rows(grid, task.t, task.x_e)).ravel()
    slots = assign_slots(via_points, task, slot_window(task, config))
    d = task.dim
    row = np.full((len(slots), 1 + d), np.nan)
    for k, via in enumerate(slots):
        if via is not None:
            base = slot_baseline(config.target, np.array([via.t]), mu_w, grid, reference)[0]
            row[k] = np.concatenate([[via.t - task.key_times[k]], via.x - base])
    mask = np.array([via is not None for via in slots])
    return SkillSample(state=state, target=row.ravel(), mask=mask)
