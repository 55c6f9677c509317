"""Per-episode metrics and their per-iteration aggregation.

* M1 = mean planar norm of the corrective force the patient-side robot applies [N] (the
  controller force; for baseline 2 the transmitted therapist force), as given by the caller;
* M2 = SPARC of the planar speed (``policy.sparc``);
* RMS planar error to x_e [m];
* key-point error, spatial: for each interior key point, the closest approach of the path within
  +-``key_window`` of its time (the patient lags the reference by ~0.4 s, so the at-time
  distance mostly measures lag), and at-time: the distance at the key time (both [m]);
* therapist effort: mean planar ||f_ext,Th|| [N] and the number of interventions (rising edges
  over the threshold with debounce, as for via-points);
* path-length ratio: planar path length over that of x_e [-].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

from policy._arrays import FloatArray, interp_rows
from policy.data import TaskSpec
from policy.errors import PolicyError
from policy.events import lowpass_force, rising_edges
from policy.sparc import planar_speed, sparc, speed_from_positions

PLANE = (0, 1)  # the task plane X-Y of the robot base frame


@dataclass(frozen=True)
class EpisodeMetrics:
    """Metrics of one episode (SI units).

    Attributes
    ----------
    m1_force : float
        Mean planar corrective force [N].
    sparc : float
        M2, SPARC of the planar speed [-].
    rms_error : float
        RMS planar distance to x_e [m].
    keypoint_error_spatial, keypoint_error_at_time : float
        Mean over key points of the spatial / at-time error [m].
    keypoint_errors_spatial, keypoint_errors_at_time : tuple of float
        Per key point [m].
    therapist_force : float
        Mean planar therapist force [N].
    n_interventions : int
        Therapist interventions (rising edges over the threshold).
    path_length_ratio : float
        Planar path length / that of x_e [-].
    """

    m1_force: float
    sparc: float
    rms_error: float
    keypoint_error_spatial: float
    keypoint_error_at_time: float
    keypoint_errors_spatial: tuple[float, ...]
    keypoint_errors_at_time: tuple[float, ...]
    therapist_force: float
    n_interventions: int
    path_length_ratio: float

    def to_dict(self) -> dict[str, float | int | list[float]]:
        """Plain-data form (tuples as lists)."""
        data = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}


@dataclass(frozen=True)
class IterationMetrics:
    """Mean and sample standard deviation (ddof = 1; 0 for one episode) over episodes.

    Attributes
    ----------
    n_episodes : int
    mean, sd : dict of str to float
        Per scalar field of :class:`EpisodeMetrics`.
    """

    n_episodes: int
    mean: dict[str, float]
    sd: dict[str, float]

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {"n_episodes": self.n_episodes, "mean": dict(self.mean), "sd": dict(self.sd)}


def mean_planar_norm(force: FloatArray, axes: tuple[int, ...] = PLANE) -> float:
    """M1: mean over samples of the planar norm of ``force`` (T, d) [N]."""
    return float(np.mean(planar_speed(force, axes)))


def path_length(x: FloatArray, axes: tuple[int, ...] = PLANE) -> float:
    """Planar length of the polyline x (T, d) [m]."""
    return float(np.sum(planar_speed(np.diff(x, axis=0), axes)))


def keypoint_errors(
    t: FloatArray, x: FloatArray, task: TaskSpec, window: float = 0.5
) -> tuple[FloatArray, FloatArray]:
    """Spatial and at-time errors (K,) [m] of the path x (T, d) at the task's key points."""
    spatial = np.empty(task.key_times.size)
    for k, (tau, point) in enumerate(zip(task.key_times, task.key_points, strict=True)):
        near = np.abs(t - tau) <= window
        if not np.any(near):
            raise PolicyError(f"no sample within +-{window} s of key time {tau:.3f} s")
        spatial[k] = np.min(planar_speed(x[near] - point))
    at_time = planar_speed(interp_rows(task.key_times, t, x) - task.key_points)
    return spatial, at_time


def episode_metrics(
    t: FloatArray,
    x: FloatArray,
    task: TaskSpec,
    corrective_force: FloatArray,
    *,
    velocity: FloatArray | None = None,
    f_therapist: FloatArray | None = None,
    force_threshold: float = 10.0,
    min_gap: float = 0.4,
    lowpass_hz: float | None = 15.0,
    key_window: float = 0.5,
) -> EpisodeMetrics:
    """All metrics of one episode.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times [s] (uniform).
    x : ndarray, shape (T, d)
        Patient-side handle position [m].
    task : TaskSpec
        Desired motion and key points.
    corrective_force : ndarray, shape (T, k)
        Force for M1 [N] (planar norm over the first two columns).
    velocity : ndarray, shape (T, k), optional
        Handle velocity [m/s]; finite differences of x if omitted.
    f_therapist : ndarray, shape (T, k), optional
        Therapist-side force [N]; zero effort if omitted.
    force_threshold, min_gap, lowpass_hz
        Intervention counting [N, s, Hz], as for via-points.
    key_window : float
        Half-width of the spatial key-point window [s].
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    _check_episode(t, x, corrective_force, velocity, f_therapist)
    speed = speed_from_positions(t, x) if velocity is None else planar_speed(velocity)
    spatial, at_time = keypoint_errors(t, x, task, key_window)
    x_e = interp_rows(t, task.t, task.x_e)
    effort, count = _therapist_effort(t, f_therapist, force_threshold, min_gap, lowpass_hz)
    return EpisodeMetrics(
        m1_force=mean_planar_norm(corrective_force),
        sparc=sparc(speed, 1.0 / float(np.median(np.diff(t)))),
        rms_error=float(np.sqrt(np.mean(planar_speed(x - x_e) ** 2))),
        keypoint_error_spatial=float(np.mean(spatial)) if spatial.size else 0.0,
        keypoint_error_at_time=float(np.mean(at_time)) if at_time.size else 0.0,
        keypoint_errors_spatial=tuple(float(v) for v in spatial),
        keypoint_errors_at_time=tuple(float(v) for v in at_time),
        therapist_force=effort,
        n_interventions=count,
        path_length_ratio=path_length(x) / path_length(task.x_e),
    )


def _check_episode(
    t: FloatArray,
    x: FloatArray,
    force: FloatArray,
    velocity: FloatArray | None,
    f_therapist: FloatArray | None,
) -> None:
    if t.ndim != 1 or t.size < 2 or x.ndim != 2 or x.shape[0] != t.size:
        raise PolicyError(f"t must be (T,) with T >= 2 and x (T, d); got {t.shape} and {x.shape}")
    arrays = (("corrective_force", force), ("velocity", velocity), ("f_therapist", f_therapist))
    for name, arr in arrays:
        if arr is None:
            continue
        shape = np.shape(arr)
        if len(shape) != 2 or shape[0] != t.size:
            raise PolicyError(
                f"{name} must have shape (T, k) with T = len(t) = {t.size}, got {shape}"
            )


def _therapist_effort(
    t: FloatArray,
    force: FloatArray | None,
    threshold: float,
    min_gap: float,
    lowpass_hz: float | None,
) -> tuple[float, int]:
    if force is None:
        return 0.0, 0
    f = np.asarray(force, dtype=float)
    filtered = lowpass_force(t, f, lowpass_hz)
    edges = rising_edges(t, np.linalg.norm(filtered, axis=1), threshold, min_gap)
    return mean_planar_norm(f), len(edges)


def aggregate_metrics(episodes: Sequence[EpisodeMetrics]) -> IterationMetrics:
    """Mean and SD over the episodes of one iteration, for every scalar metric."""
    if not episodes:
        raise PolicyError("need at least one EpisodeMetrics to aggregate, got 0")
    names = [f.name for f in fields(EpisodeMetrics) if not f.name.startswith("keypoint_errors")]
    values = {n: np.array([float(getattr(e, n)) for e in episodes]) for n in names}
    ddof = 1 if len(episodes) > 1 else 0
    mean = {n: float(np.mean(v)) for n, v in values.items()}
    sd = {n: float(np.std(v, ddof=ddof)) for n, v in values.items()}
    return IterationMetrics(n_episodes=len(episodes), mean=mean, sd=sd)
