"""Per-step row copies as plain byte copies.

The 1 kHz loop logs a dozen small MjData arrays per step into rows of preallocated arrays.
numpy's ``log[k] = view`` parses the index and builds a row view on every call; assigning a
byte slice of a :func:`byte_view` (``log_bytes[k * w:(k + 1) * w] = source_bytes``, with
``w = row_bytes(log)``) is one memcpy at about half the cost, and writes the same bytes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

from control.types import FloatArray

T = TypeVar("T")


def byte_view(array: np.ndarray) -> memoryview:
    """A writable or read-only flat byte view of the C-contiguous ``array`` (shares memory)."""
    if not array.flags.c_contiguous:
        raise ValueError("a byte view needs a C-contiguous array; copy it or log a slice of it")
    return array.data.cast("B")


def float_view(array: np.ndarray) -> memoryview[float]:
    """A writable 1-D float64 memoryview of the C-contiguous ``array`` (shares memory): the
    loop's per-step item writes and ``tolist`` reads of Python floats cost about half of
    numpy's on it (``view[0] = x``: ~37 ns vs ~80 ns) and store the same bytes."""
    if array.dtype != np.float64 or array.ndim != 1 or not array.flags.c_contiguous:
        raise ValueError(
            f"a float view needs a C-contiguous 1-D float64 array, got {array.dtype} "
            f"{array.shape}; pass a row of it"
        )
    return array.data.cast("B").cast("d")  # via bytes: a typed float view


def row_bytes(log: np.ndarray) -> int:
    """Bytes of one row (first axis) of ``log`` [bytes]."""
    return int(log[0].nbytes) if len(log) else 0


class LogBuffers:
    """Per-step log arrays kept from one run to the next on the same rig (one pool per MjData).

    A run writes every row it later reads (rows 0..n-1 of each log, in step order), so a reused
    buffer holds the same values a fresh one would; reusing it saves allocating and first
    touching about 14 MB per 10 s episode. One run at a time per rig, like its MjData.
    """

    def __init__(self) -> None:
        self._arrays: dict[str, FloatArray] = {}
        self._helpers: dict[str, Any] = {}

    def get(self, name: str, shape: tuple[int, ...]) -> FloatArray:
        """An uninitialised C-contiguous array of ``shape`` named ``name``: the first
        ``shape[0]`` rows of a kept buffer with at least that many rows."""
        kept = self._arrays.get(name)
        if kept is None or kept.shape[1:] != shape[1:] or len(kept) < shape[0]:
            kept = self._arrays[name] = np.zeros(shape)
        return kept[: shape[0]]

    def helper(self, name: str, make: Callable[[], T]) -> T:
        """The object ``make()`` built at the first call with ``name`` (e.g. index tables
        derived from the rig's model)."""
        if name not in self._helpers:
            self._helpers[name] = make()
        return cast(T, self._helpers[name])
