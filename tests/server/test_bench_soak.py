"""``telerehab bench soak``: its verdict on growth, and a short run against a real server.

The verdict must catch the leak the soak exists for (before the pooled workers: three
descriptors and ~2 MB per session, never returned) and must not be fooled by warm-up in the
first half or by noise around a flat line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.bench.soak import LIMITS, verdict
from server.cli import main as cli


def _rows(minutes: int, **series: np.ndarray) -> list[dict[str, float]]:
    base = {"fds": 90.0, "rss_mb": 700.0, "health_ms": 2.0, "overrun_worst_pct": 0.3}
    rows = []
    for k in range(minutes):
        row = {"t_s": 60.0 * (k + 1), **base}
        row.update({name: float(values[k]) for name, values in series.items()})
        rows.append(row)
    return rows


def test_a_descriptor_and_memory_leak_is_judged_unbounded() -> None:
    sessions = 60 * np.arange(1, 11)  # ~60 sessions a minute, 10 minutes
    leaky = _rows(10, fds=90 + 3 * sessions, rss_mb=700 + 2.3 * sessions)
    judged = verdict(leaky)
    assert judged["passed"] is False
    assert judged["unbounded"] == ["fds", "rss_mb"]
    assert judged["growth_per_minute"]["fds"] == pytest.approx(180.0)


def test_warm_up_and_noise_around_a_flat_line_are_bounded() -> None:
    rng = np.random.default_rng(7)
    warm = np.r_[np.linspace(400, 700, 5), np.full(5, 700.0)]  # workers spawn, then flat
    rows = _rows(10, rss_mb=warm + rng.normal(0, 3, 10), fds=90 + rng.integers(-2, 3, 10))
    judged = verdict(rows)
    assert judged["passed"] is True
    assert judged["unbounded"] == []
    assert set(judged["growth_per_minute"]) == set(LIMITS)


def test_a_growing_health_latency_or_overrun_fails_the_soak() -> None:
    slow = verdict(_rows(10, health_ms=2.0 + 10.0 * np.arange(10)))
    late = verdict(_rows(10, overrun_worst_pct=0.3 + 0.5 * np.arange(10)))
    assert (slow["unbounded"], late["unbounded"]) == (["health_ms"], ["overrun_worst_pct"])


def test_a_run_shorter_than_the_warm_up_is_reported_not_judged() -> None:
    rows = _rows(3, fds=90 + 100 * np.arange(3))
    assert verdict(rows)["passed"] is None  # 3 rows, 3 minutes: too short to call either way


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_soak_drives_a_real_server_with_sessions_and_clients(
    capsys: pytest.CaptureFixture[str],
) -> None:
    options = ["--minutes", "0.5", "--lanes", "2", "--clients", "4", "--interval", "10"]
    assert cli(["bench", "soak", "--json", *options]) == 0  # too short to be judged: exit 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    rows = result["rows"]
    assert len(rows) == 3
    assert result["passed"] is None
    assert len(captured.err.strip().splitlines()) == 3  # a row printed as it was measured
    assert sum(r["episodes"] for r in rows) >= 2  # both lanes ended at least one session
    assert sum(r["not_completed"] for r in rows) == 0
    assert sum(r["connects"] for r in rows) >= 4  # every client connected ...
    assert sum(r["messages"] for r in rows) > 100  # ... and received the streams
    assert sum(r["client_errors"] for r in rows) == 0
    assert all(r["fds"] > 0 and r["rss_mb"] > 0 and r["health_ms"] > 0 for r in rows)
    assert all(r["cpu_cores"]["ours"] > 0.0 for r in rows)  # the server and its workers
    spans = [r["to_episode_s"] for r in rows if r["to_episode_s"] is not None]
    assert spans  # start -> episode, as measured
    assert all(0.0 < s < 60.0 for s in spans)
    assert result["client_refusals"] == {}
