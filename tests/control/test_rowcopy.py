"""The loop's byte-view row copies write exactly what numpy's row assignment writes."""

from __future__ import annotations

import numpy as np
import pytest

from control.rowcopy import byte_view, row_bytes


def test_a_byte_row_copy_writes_the_same_bits_as_a_numpy_row_assignment() -> None:
    source = np.array([1.0 / 3.0, -0.0, np.nan, np.inf, 5e-324, -2.5])
    by_numpy, by_bytes = np.zeros((4, 6)), np.zeros((4, 6))
    by_numpy[2] = source
    w = row_bytes(by_bytes)
    byte_view(by_bytes)[2 * w : 3 * w] = byte_view(source)
    assert w == 6 * 8
    assert by_bytes.tobytes() == by_numpy.tobytes()


def test_a_byte_view_of_a_strided_array_is_refused_with_what_would_work() -> None:
    with pytest.raises(ValueError, match="C-contiguous"):
        byte_view(np.zeros((4, 6))[:, ::2])
