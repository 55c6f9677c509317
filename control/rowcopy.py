"""Per-step row copies as plain byte copies.

The 1 kHz loop logs a dozen small MjData arrays per step into rows of preallocated arrays.
numpy's ``log[k] = view`` parses the index and builds a row view on every call; assigning a
byte slice of a :func:`byte_view` (``log_bytes[k * w:(k + 1) * w] = source_bytes``, with
``w = row_bytes(log)``) is one memcpy at about half the cost, and writes the same bytes.
"""

from __future__ import annotations

import numpy as np


def byte_view(array: np.ndarray) -> memoryview:
    """A writable or read-only flat byte view of the C-contiguous ``array`` (shares memory)."""
    if not array.flags.c_contiguous:
        raise ValueError("a byte view needs a C-contiguous array; copy it or log a slice of it")
    return array.data.cast("B")


def row_bytes(log: np.ndarray) -> int:
    """Bytes of one row (first axis) of ``log`` [bytes]."""
    return int(log[0].nbytes) if len(log) else 0
