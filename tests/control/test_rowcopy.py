"""The loop's byte-view row copies write exactly what numpy's row assignment writes, and log
buffers reused between runs give the records fresh ones give."""

from __future__ import annotations

import numpy as np
import pytest

from control.config import EpisodeConfig
from control.episode import Testbed
from control.record import array_fields
from control.rowcopy import LogBuffers, byte_view, float_view, row_bytes
from control.tasks import DesiredMotion, named_task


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


def test_a_float_view_writes_and_reads_the_same_bits_as_numpy_item_access() -> None:
    values = [1.0 / 3.0, -0.0, float("nan"), float("inf"), 5e-324, -2.5]
    by_numpy, by_view = np.zeros((2, 6)), np.zeros((2, 6))
    view = float_view(by_view[1])
    for i, v in enumerate(values):
        by_numpy[1, i] = v
        view[i] = v
    assert by_view.tobytes() == by_numpy.tobytes()
    assert np.array(view.tolist()).tobytes() == np.array(by_numpy[1].tolist()).tobytes()


@pytest.mark.parametrize(
    "array",
    [np.zeros((2, 6)), np.zeros(6, dtype=np.float32), np.zeros(12)[::2]],
    ids=["2-D", "float32", "strided"],
)
def test_a_float_view_of_anything_but_a_contiguous_float64_row_is_refused(
    array: np.ndarray,
) -> None:
    with pytest.raises(ValueError, match="C-contiguous 1-D float64 array"):
        float_view(array)


def test_log_buffers_hand_out_a_kept_buffer_again_and_grow_when_a_run_is_longer() -> None:
    logs = LogBuffers()
    first = logs.get("q", (10, 14))
    shorter = logs.get("q", (4, 14))
    assert shorter.shape == (4, 14)
    assert np.shares_memory(first, shorter)
    assert shorter.flags.c_contiguous  # byte views of it work
    longer = logs.get("q", (12, 14))
    assert longer.shape == (12, 14)
    assert not np.shares_memory(first, longer)
    assert logs.get("q", (3, 7)).shape == (3, 7)  # another row shape: its own buffer


def test_episodes_on_a_reused_rig_equal_episodes_on_fresh_rigs() -> None:
    short = DesiredMotion(named_task("triangle").corners, duration=4.0, name="triangle")
    long = DesiredMotion(named_task("triangle").corners, duration=5.0, name="triangle")
    cfg = EpisodeConfig(method="proposed", seed=3)
    reused = Testbed(cfg)
    on_reused = [reused.run_episode(task, cfg) for task in (long, short, long)]
    on_fresh = [Testbed(cfg).run_episode(task, cfg) for task in (long, short, long)]
    for a, b in zip(on_reused, on_fresh, strict=True):
        for name in array_fields():
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
