"""An episode record as CSV: one header row with units, one row per sample.

Columns: an array of shape (T,) is one column ``name[unit]``; (T, k) gives k columns
``name_x[unit]``, ``name_y[unit]``, ``name_z[unit]`` for k <= 3, else ``name_0[unit]``...;
higher ranks are flattened in C order. Units come from the record's stored metadata, else
from ``GUESSED_UNITS``, else ``1`` for dimensionless counters/flags and ``?`` when unknown.
"""

from __future__ import annotations

import io
import re
from collections.abc import Mapping

import numpy as np

GUESSED_UNITS: tuple[tuple[str, str], ...] = (
    (r"(overrun|flag|count|index|^n_)", "1"),
    (r"^(t|time)(_.*)?$", "s"),
    (r"^(f|force)(_.*)?$|_force$|^f[a-z]*_", "N"),
    (r"^(v|xd|vel|velocity)(_.*)?$|_vel$", "m/s"),
    (r"^(k|stiffness)(_.*)?$", "N/m"),
    (r"^(d|damping)(_.*)?$", "N*s/m"),
    (r"^(x|pos|position)(_.*)?$|_pos$", "m"),
    (r"^(q)(_.*)?$", "rad"),
)
AXES = ("x", "y", "z")


def unit_for(name: str, units: Mapping[str, str]) -> str:
    if name in units:
        return units[name]
    for pattern, unit in GUESSED_UNITS:
        if re.search(pattern, name):
            return unit
    return "?"


def column_names(name: str, shape: tuple[int, ...], unit: str) -> list[str]:
    if len(shape) == 1:
        return [f"{name}[{unit}]"]
    width = int(np.prod(shape[1:]))
    labels = AXES[:width] if len(shape) == 2 and width <= 3 else [str(i) for i in range(width)]
    return [f"{name}_{label}[{unit}]" for label in labels]


def record_to_csv(record: Mapping[str, np.ndarray], units: Mapping[str, str]) -> str:
    """CSV text of ``record`` (fields in stored order)."""
    headers: list[str] = []
    columns: list[np.ndarray] = []
    for name, value in record.items():
        array = np.asarray(value)
        headers += column_names(name, array.shape, unit_for(name, units))
        columns.append(array.reshape(array.shape[0], -1).astype(float))
    buffer = io.StringIO()
    buffer.write(",".join(headers) + "\n")
    if columns:
        np.savetxt(buffer, np.hstack(columns), delimiter=",", fmt="%.9g")
    return buffer.getvalue()
