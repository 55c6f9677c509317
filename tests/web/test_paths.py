"""Polylines of the views: shapes viser accepts, dotted references, the GMR band, and the
bounded path history."""

from __future__ import annotations

import numpy as np
import pytest

from web import paths

BASE = (0.0, -0.6, 0.0)


def test_to_world_adds_the_base_and_the_task_height() -> None:
    world = paths.to_world(np.array([[0.5, 0.1]]), BASE, 0.4, lift=0.01)
    assert world.tolist() == [[0.5, pytest.approx(-0.5), pytest.approx(0.41)]]


def test_segments_join_consecutive_points_and_close_on_request() -> None:
    pts = paths.to_world(np.array([[0, 0], [1, 0], [1, 1]], float), BASE, 0.4)
    assert paths.segments(pts).shape == (2, 2, 3)
    closed = paths.segments(pts, closed=True)
    assert closed.shape == (3, 2, 3)
    assert np.allclose(closed[-1, 1], pts[0])


def test_too_few_points_still_give_one_segment_for_viser() -> None:
    assert paths.segments(np.zeros((1, 3))).shape == (1, 2, 3)
    assert paths.dotted(np.zeros((0, 3))).shape == (1, 2, 3)


def test_dotted_dashes_are_as_long_as_asked_with_equal_gaps() -> None:
    line = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    dashes = paths.dotted(line, dash=0.1)
    lengths = np.linalg.norm(dashes[:, 1] - dashes[:, 0], axis=1)
    assert len(dashes) == 5
    assert np.allclose(lengths, 0.1, atol=1e-6)
    assert np.allclose(dashes[1, 0, 0] - dashes[0, 1, 0], 0.1)


def test_decimate_keeps_first_and_last_and_bounds_the_count() -> None:
    pts = np.arange(1000.0).reshape(-1, 1)
    out = paths.decimate(pts, 50)
    assert len(out) <= 50
    assert out[0] == 0
    assert out[-1] == 999


def test_band_is_a_triangle_strip_two_sd_wide_along_the_normal() -> None:
    mean = np.column_stack([np.linspace(0.4, 0.6, 20), np.zeros(20)])  # along +x
    sd = np.tile([0.05, 0.01], (20, 1))  # only the y SD is across the path
    vertices, faces = paths.band_mesh(mean, sd, BASE, 0.4, k=2.0)
    assert vertices.shape == (40, 3)
    assert faces.shape == (38, 3)
    assert faces.max() == 39
    width = vertices[0::2, 1] - vertices[1::2, 1]
    assert np.allclose(np.abs(width), 2 * 2 * 0.01, atol=1e-6)


def test_history_bounds_the_running_path_and_keeps_the_last_episodes() -> None:
    history = paths.PathHistory(keep=3, max_points=50, finished_points=20)
    for episode in range(5):
        for k in range(400):
            history.add((0, episode), (k * 1e-3, 0.0))
        assert len(history.current) <= 50
    assert len(history.previous) == 3
    assert history.version == 4
    assert all(len(p) <= 20 for p in history.previous)
    assert history.current[0, 0] == 0.0  # the running episode starts fresh


def test_many_paths_never_join_across_paths() -> None:
    a = np.array([[0.0, 0.0], [0.1, 0.0]])
    b = np.array([[0.5, 0.5], [0.6, 0.5]])
    segs = paths.many_segments([a, b], BASE, 0.4)
    assert segs.shape == (2, 2, 3)
    assert not np.allclose(segs[0, 1], segs[1, 0])
