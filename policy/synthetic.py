"""Synthetic tasks, toy patients and a toy therapist for tests and the benchmark.

This is not a human model (the simulated humans live in ``control/``); it produces data with the
right shape, scale and failure modes: a patient that lags and cuts corners, smooth noise, time
jitter, and a therapist who pushes toward the interior corners the patient misses.

Toy patient (a closed loop in which the patient follows a fraction ``gain`` of a reference
shift, with lag): ``x = pref + gain * (lowpass_tau(x_r) - pref) + noise``, where ``pref`` is x_e
lagged by ``lag`` seconds, shrunk by ``shrink`` about the centroid of the task's vertices and
low-passed with ``pref_tau`` (the feasibility run's patient intent, docs/decisions.md §3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter, lfilter_zi

from policy._arrays import FloatArray, interp_rows
from policy.data import Demonstration, Reference, TaskSpec

TRIANGLE = ((0.40, -0.15), (0.65, 0.0), (0.40, 0.15))  # [m], docs/decisions.md §3


def minimum_jerk(s: FloatArray) -> FloatArray:
    """Minimum-jerk phase 10 s^3 - 15 s^4 + 6 s^5 for s in [0, 1]."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def polygon_task(
    vertices: Sequence[Sequence[float]], duration: float = 10.0, rate: float = 1000.0
) -> TaskSpec:
    """Closed polygon start -> v1 -> ... -> start, minimum jerk per side, equal side durations.

    Parameters
    ----------
    vertices : sequence of (d,) points [m]
        The first vertex is the start (and end).
    duration : float
        dT [s].
    rate : float
        Sampling rate of x_e [Hz].
    """
    corners = np.asarray(vertices, dtype=float)
    closed = np.vstack([corners, corners[:1]])
    n_sides = corners.shape[0]
    t = np.arange(int(round(duration * rate)) + 1) / rate
    side_t = duration / n_sides
    side = np.minimum((t / side_t).astype(int), n_sides - 1)
    s = minimum_jerk(np.clip(t / side_t - side, 0.0, 1.0))[:, None]
    x_e = closed[side] + s * (closed[side + 1] - closed[side])
    key_times = side_t * np.arange(1, n_sides)
    return TaskSpec(t=t, x_e=x_e, duration=duration, key_times=key_times, key_points=corners[1:])


def triangle_task(duration: float = 10.0, rate: float = 1000.0) -> TaskSpec:
    """The triangle A(0.40,-0.15) -> B(0.65,0) -> C(0.40,0.15) -> A of the feasibility run."""
    return polygon_task(TRIANGLE, duration, rate)


@dataclass(frozen=True)
class ToyPatient:
    """Parameters of the toy patient.

    Attributes
    ----------
    gain : float
        Fraction g of a (low-passed) reference deviation from the preference followed [-].
    lag : float
        Delay of the preference behind x_e [s].
    shrink : float
        Scale of the preference about the vertex centroid [-] (< 1 cuts corners).
    pref_tau : float
        Time constant of the low-pass rounding the preference [s] (0 = off).
    follow_tau : float
        Time constant of the low-pass through which the reference acts [s].
    noise_sd : float
        Standard deviation of the smooth position noise [m].
    noise_tau : float
        Correlation time of the noise [s].
    time_jitter : float
        Relative standard deviation of a per-episode time scaling [-].
    """

    gain: float = 0.4
    lag: float = 0.15
    shrink: float = 0.8
    pref_tau: float = 0.25
    follow_tau: float = 0.25
    noise_sd: float = 0.004
    noise_tau: float = 0.3
    time_jitter: float = 0.01


def preferred_motion(task: TaskSpec, patient: ToyPatient, time_scale: float = 1.0) -> FloatArray:
    """The patient's own motion: x_e lagged, shrunk and rounded, (T, d) [m]."""
    centroid = np.vstack([task.x_e[:1], task.key_points]).mean(axis=0)
    warped = np.clip(task.t * time_scale - patient.lag, 0.0, task.duration)
    pref = centroid + patient.shrink * (task.desired_at(warped) - centroid)
    if patient.pref_tau <= 0:
        return pref
    return lowpass(pref, float(task.t[1] - task.t[0]), patient.pref_tau)


def lowpass(signal: FloatArray, dt: float, tau: float) -> FloatArray:
    """Causal first-order low-pass along axis 0, started at rest on the first sample."""
    a = float(np.exp(-dt / tau))
    b, den = np.array([1.0 - a]), np.array([1.0, -a])
    zi = lfilter_zi(b, den)[:, None] * signal[:1]
    out, _ = lfilter(b, den, signal, axis=0, zi=zi)
    return np.asarray(out)


def smooth_noise(
    rng: np.random.Generator, shape: tuple[int, int], dt: float, sd: float, tau: float
) -> FloatArray:
    """Stationary AR(1) noise with standard deviation ``sd`` and correlation time ``tau`` [s]."""
    a = float(np.exp(-dt / tau))
    white = rng.standard_normal(shape) * sd * np.sqrt(1.0 - a * a)
    zi = rng.standard_normal(shape[1]) * sd
    out, _ = lfilter([1.0], [1.0, -a], white, axis=0, zi=a * zi[None, :])
    return np.asarray(out)


def toy_patient_motion(
    task: TaskSpec, reference: Reference, rng: np.random.Generator, patient: ToyPatient
) -> FloatArray:
    """One episode of the toy patient following ``reference``, (T, d) on ``task.t`` [m]."""
    dt = float(task.t[1] - task.t[0])
    scale = 1.0 + patient.time_jitter * float(rng.standard_normal())
    pref = preferred_motion(task, patient, scale)
    x_r = interp_rows(task.t, reference.t, reference.position)
    follow = lowpass(x_r, dt, patient.follow_tau) if patient.follow_tau > 0 else x_r
    noise = smooth_noise(rng, pref.shape, dt, patient.noise_sd, patient.noise_tau)
    return pref + patient.gain * (follow - pref) + noise


@dataclass(frozen=True)
class ToyTherapist:
    """A therapist who pushes toward each interior corner the patient misses.

    Attributes
    ----------
    peak : float
        Peak of the raised-cosine push [N].
    duration : float
        Push duration [s].
    start : float
        Push start relative to the corner time [s].
    tolerance : float
        Push only if the patient's closest approach within +-window misses the corner by more [m].
    window : float
        Half-width of the time window around the corner time [s].
    """

    peak: float = 15.0
    duration: float = 0.6
    start: float = -0.1
    tolerance: float = 0.01
    window: float = 0.3


def toy_therapist_force(task: TaskSpec, x: FloatArray, therapist: ToyTherapist) -> FloatArray:
    """Therapist-side force (T, d) [N]: raised-cosine pushes toward the missed corners."""
    force = np.zeros_like(x)
    for tau, corner in zip(task.key_times, task.key_points, strict=True):
        near = np.abs(task.t - tau) <= therapist.window
        if np.min(np.linalg.norm(x[near] - corner, axis=1)) <= therapist.tolerance:
            continue
        s = (task.t - tau - therapist.start) / therapist.duration
        active = (s >= 0.0) & (s <= 1.0)
        k0 = int(np.argmax(active))
        direction = (corner - x[k0]) / np.linalg.norm(corner - x[k0])
        profile = 0.5 * therapist.peak * (1.0 - np.cos(2.0 * np.pi * s[active]))
        force[active] += profile[:, None] * direction
    return force


def toy_demonstrations(
    task: TaskSpec,
    reference: Reference,
    rng: np.random.Generator,
    n_episodes: int = 5,
    patient: ToyPatient | None = None,
    therapist: ToyTherapist | None = None,
) -> list[Demonstration]:
    """``n_episodes`` toy episodes on ``reference``; ``therapist=None`` gives zero force."""
    who = patient or ToyPatient()
    demos = []
    for _ in range(n_episodes):
        x = toy_patient_motion(task, reference, rng, who)
        force = np.zeros_like(x) if therapist is None else toy_therapist_force(task, x, therapist)
        demos.append(Demonstration(t=task.t, x=x, f_therapist=force))
    return demos
