"""Array checks shared by the policy modules.

The helpers convert inputs to read-only float64 arrays and raise :class:`PolicyError` with the
field name, the expected shape and the shape that was found.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from policy.errors import PolicyError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def frozen_array(name: str, value: Any, ndim: int, *, allow_nan: bool = False) -> FloatArray:
    """Return ``value`` as a read-only float64 copy with ``ndim`` dimensions.

    Raises
    ------
    PolicyError
        If the value cannot be converted, has another number of dimensions, or holds inf
        (or NaN, unless ``allow_nan``).
    """
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"{name} must be a numeric array: {exc}") from exc
    if arr.ndim != ndim:
        raise PolicyError(f"{name} must be a {ndim}-D array, got shape {arr.shape}")
    bad = np.isinf(arr) if allow_nan else ~np.isfinite(arr)
    if np.any(bad):
        raise PolicyError(f"{name} must be finite; it holds NaN or inf")
    arr.setflags(write=False)
    return arr


def require_shape(name: str, arr: FloatArray, expected: tuple[int | None, ...], hint: str) -> None:
    """Raise if ``arr.shape`` does not match ``expected`` (``None`` matches any length).

    ``hint`` spells the expected shape in words, e.g. ``"(T, d) with T = len(t)"``.
    """
    ok = len(arr.shape) == len(expected) and all(
        want is None or want == got for want, got in zip(expected, arr.shape, strict=True)
    )
    if not ok:
        raise PolicyError(f"{name} must have shape {hint}, got {arr.shape}")


def require_increasing(name: str, t: FloatArray) -> None:
    """Raise unless the 1-D time array ``t`` [s] is strictly increasing with >= 2 samples."""
    if t.size < 2:
        raise PolicyError(f"{name} needs at least 2 samples, got {t.size}")
    if np.any(np.diff(t) <= 0.0):
        raise PolicyError(f"{name} must be strictly increasing [s]")


def interp_rows(tq: FloatArray, t: FloatArray, values: FloatArray) -> FloatArray:
    """Linearly interpolate the rows of ``values`` (T, ...) at times ``tq`` (Q,), clamped at ends.

    Returns
    -------
    ndarray, shape (Q, ...)
    """
    flat = values.reshape(values.shape[0], -1)
    out = np.empty((tq.size, flat.shape[1]))
    for col in range(flat.shape[1]):
        out[:, col] = np.interp(tq, t, flat[:, col])
    return out.reshape((tq.size, *values.shape[1:]))
