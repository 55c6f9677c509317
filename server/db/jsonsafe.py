"""Make values safe for JSON columns: numpy scalars/arrays to Python, NaN/inf to ``None``.

PostgreSQL's ``json`` type rejects ``NaN``; a metric that could not be computed is stored
as ``null`` instead.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def json_safe(value: Any) -> Any:
    """A copy of ``value`` built from dict/list/str/int/float/bool/None only."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, str | int | bool):
        return value
    raise TypeError(f"value of type {type(value).__name__} cannot be stored as JSON")
