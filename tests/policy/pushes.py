"""A browser therapist's pushes for policy tests: 20-30 N at any time, in any direction.

Unlike :class:`policy.synthetic.ToyTherapist` (raised-cosine pushes toward missed corners), a
person dragging in the 3D view pushes wherever they like, hard (up to the 30 N clamp), and the
patient's arm yields: the pushed motion enters the demonstrations, so the patient's mean mu_w
carries the push's speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from policy import Demonstration, Reference, TaskSpec
from policy.synthetic import ToyPatient, lowpass, toy_patient_motion


@dataclass(frozen=True)
class Push:
    """One push: onset [s], duration [s], peak force (fx, fy) [N] of a raised cosine."""

    start: float
    duration: float
    fx: float
    fy: float


def push_force(task: TaskSpec, pushes: Sequence[Push]) -> np.ndarray:
    """Therapist force (T, 2) [N] on ``task.t``: the sum of the pushes."""
    force = np.zeros_like(task.x_e)
    for p in pushes:
        s = (task.t - p.start) / p.duration
        on = (s >= 0.0) & (s <= 1.0)
        profile = 0.5 * (1.0 - np.cos(2.0 * np.pi * s[on]))
        force[on] += profile[:, None] * np.array([p.fx, p.fy])
    return force


def pushed_demonstration(
    task: TaskSpec,
    reference: Reference,
    rng: np.random.Generator,
    pushes: Sequence[Push],
    stiffness: float = 400.0,
    tau: float = 0.1,
) -> Demonstration:
    """The toy patient on ``reference``, displaced by force / ``stiffness`` [N/m] through a
    first-order lag ``tau`` [s] while the pushes act."""
    x = toy_patient_motion(task, reference, rng, ToyPatient())
    force = push_force(task, pushes)
    dt = float(task.t[1] - task.t[0])
    return Demonstration(t=task.t, x=x + lowpass(force / stiffness, dt, tau), f_therapist=force)


def random_pushes(
    rng: np.random.Generator, task: TaskSpec, count: int, low: float = 20.0, high: float = 30.0
) -> list[Push]:
    """``count`` pushes of ``low``-``high`` N at random times and directions."""
    out = []
    for _ in range(count):
        start = float(rng.uniform(0.3, task.duration - 1.0))
        angle, peak = float(rng.uniform(0.0, 2.0 * np.pi)), float(rng.uniform(low, high))
        out.append(Push(start, 0.8, peak * np.cos(angle), peak * np.sin(angle)))
    return out
