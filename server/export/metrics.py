"""Aggregate per-episode metric dicts into per-iteration mean and SD."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np


def numeric(value: Any) -> float | None:
    """``value`` as a finite float, or ``None`` (missing, text, NaN, bool)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def mean_sd(values: Iterable[Any]) -> tuple[float | None, float | None]:
    """Mean and sample SD (ddof=1) of the finite numbers; SD is ``None`` below 2 values."""
    finite = [v for v in (numeric(x) for x in values) if v is not None]
    if not finite:
        return None, None
    sd = statistics.stdev(finite) if len(finite) >= 2 else None
    return statistics.fmean(finite), sd


def aggregate(metrics: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> dict[str, float | None]:
    """``{"<key>_mean": ..., "<key>_sd": ...}`` for each key over the episodes' dicts."""
    out: dict[str, float | None] = {}
    for key in keys:
        out[f"{key}_mean"], out[f"{key}_sd"] = mean_sd(m.get(key) for m in metrics)
    return out


def trend(values: Sequence[float | None]) -> tuple[float | None, float | None, float | None]:
    """First, last and least-squares slope per step of the non-missing values."""
    points = [(i, v) for i, v in enumerate(values) if v is not None]
    if not points:
        return None, None, None
    slope = None
    if len(points) >= 2:
        x, y = np.array(points, dtype=float).T
        slope = float(np.polyfit(x, y, 1)[0])
    return points[0][1], points[-1][1], slope
