"""Session-data schemas: iterations, per-episode metrics, summary.

Arrays travel as nested JSON lists in the stored shape (first axis = time/sample);
non-finite values become ``null``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from server.schemas.common import PublicModel
from server.schemas.sessions import SessionPublic

METRIC_KEYS = (
    "M1",
    "M2",
    "rms_error",
    "keypoint_error",
    "therapist_force_mean",
    "interventions",
    "path_length_ratio",
)


class IterationBrief(PublicModel):
    index: int
    created_at: datetime
    via_point_count: int
    metrics: dict[str, Any]


class IterationsPublic(PublicModel):
    items: list[IterationBrief]
    total: int


class IterationPublic(PublicModel):
    """One iteration's policy update; ``gmr_mean`` (N, d), ``gmr_cov`` (N, d, d)."""

    index: int
    created_at: datetime
    reference: dict[str, Any] = Field(description="next reference arrays, e.g. t [s], x [m]")
    gmr_mean: Any | None
    gmr_cov: Any | None
    via_points: list[Any]
    therapist_state: dict[str, Any] | None
    metrics: dict[str, Any]
    checksums: dict[str, str]


class EpisodeMetricsPublic(PublicModel):
    """Metrics of one stored episode (units: M1 [N], M2 [1], errors [m], force [N])."""

    index: int
    iteration: int
    M1: float | None = None
    M2: float | None = None
    rms_error: float | None = None
    keypoint_error: float | None = None
    keypoint_error_at_time: Any | None = None
    therapist_force_mean: float | None = None
    interventions: float | None = None
    path_length_ratio: float | None = None
    n_samples: int
    partial: bool = Field(
        default=False,
        description="cut short by a stop or e-stop: the samples are kept as evidence, but the "
        "episode has no metrics and is in no mean, SD or policy update",
    )
    record_pruned_at: datetime | None = Field(
        default=None,
        description="when the retention policy removed the 1 kHz record (its download then "
        "answers 410); the metrics, incidents and record_sha256 of what was stored stay",
    )
    record_sha256: str
    started_at: datetime | None
    created_at: datetime
    metrics: dict[str, Any] = Field(description="every stored metric, as the runner wrote it")


class IterationMetricsPublic(PublicModel):
    """Mean and sample SD (ddof=1; null below 2 episodes) over an iteration's episodes."""

    index: int
    n_episodes: int
    M1_mean: float | None = None
    M1_sd: float | None = None
    M2_mean: float | None = None
    M2_sd: float | None = None
    rms_error_mean: float | None = None
    rms_error_sd: float | None = None
    keypoint_error_mean: float | None = None
    keypoint_error_sd: float | None = None
    therapist_force_mean_mean: float | None = None
    therapist_force_mean_sd: float | None = None
    interventions_mean: float | None = None
    interventions_sd: float | None = None
    path_length_ratio_mean: float | None = None
    path_length_ratio_sd: float | None = None
    iteration_metrics: dict[str, Any] | None = Field(
        default=None, description="metrics stored with the iteration's policy update"
    )
    episodes: list[EpisodeMetricsPublic]


class MetricsPublic(PublicModel):
    session_id: int
    iterations: list[IterationMetricsPublic]


class TrendPublic(PublicModel):
    """How a metric's iteration mean moved: first, last, and least-squares slope."""

    first: float | None
    last: float | None
    slope_per_iteration: float | None


class SessionSummaryPublic(PublicModel):
    session: SessionPublic
    episodes_expected: int
    episodes_stored: int
    iterations_stored: int
    active_duration_s: float | None = Field(description="started -> ended (or now) [s]")
    M1: TrendPublic
    M2: TrendPublic
    keypoint_error: TrendPublic
