"""``telerehab bench viz``: the 3D views' stream through the proxy, with 1 and 4 viewers.

One run: a service in this process (temporary SQLite), one ``realtime`` session with
simulated humans; while its episode runs, ``counts`` raw viser clients (see
:mod:`server.bench.probe`) connect through ``/viz/{id}/therapist`` one group after the
other. Per group: probe updates per second, latency p50/p95 (publisher ``perf_counter`` to
arrival) and received bandwidth per viewer; plus this process's CPU share (web process:
uvicorn, viser, publisher threads and the measuring clients; the control worker is another
process).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.bench.local import login, start_realtime_session, wait_for_episode
from server.bench.probe import StreamStats, watch_many

PASSWORD = "bench-viz-password"


@contextmanager
def _service(tmp: Path) -> Iterator[tuple[str, Any]]:
    from server.bench.local import local_service

    with local_service(tmp, "viz", PASSWORD) as (base, app):
        yield base, app


def _start(base: str) -> tuple[httpx.Client, str, int]:
    client, token = login(base, "viz", PASSWORD)
    patient = client.post("/api/patients", json={"code": "BENCH-VIZ"}).json()["id"]
    return client, token, start_realtime_session(client, patient, episodes=3)


def _wait_for_episode(app: Any, sid: int) -> None:
    wait_for_episode(app, sid)


def _group(url: str, viewers: int, seconds: float) -> dict[str, Any]:
    cpu0, wall0 = time.process_time(), time.perf_counter()
    with ThreadPoolExecutor(1) as pool:  # the clients' event loop, off the caller's thread
        stats: list[StreamStats] = pool.submit(watch_many, url, seconds, viewers).result()
    cpu = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
    latencies = np.concatenate([np.asarray(s.latencies) for s in stats]) * 1e3
    return {
        "viewers": viewers,
        "rate_hz": [round(s.rate, 1) for s in stats],
        "latency_p50_ms": round(float(np.quantile(latencies, 0.5)), 2),
        "latency_p95_ms": round(float(np.quantile(latencies, 0.95)), 2),
        "latency_max_ms": round(float(latencies.max()), 2),
        "kB_per_s_per_viewer": [round(s.bandwidth / 1e3, 1) for s in stats],
        "web_process_cpu_percent": round(100 * cpu, 1),
    }


def run_viz_benchmark(counts: tuple[int, ...] = (1, 4), seconds: float = 5.0) -> dict[str, Any]:
    """Stream figures per viewer count, all from one session in one run."""
    with tempfile.TemporaryDirectory() as tmp, _service(Path(tmp)) as (base, app):
        client, token, sid = _start(base)
        _wait_for_episode(app, sid)
        url = base.replace("http", "ws") + f"/viz/{sid}/therapist?token={token}"
        rows = [_group(url, n, seconds) for n in counts]
        client.post(f"/api/sessions/{sid}/stop")
    return {"seconds": seconds, "view": "therapist, through the /viz proxy", "groups": rows}


def format_viz_benchmark(result: dict[str, Any]) -> str:
    lines = [f"bench viz: {result['view']}, {result['seconds']} s per group"]
    for g in result["groups"]:
        lines.append(
            f"  {g['viewers']} viewer(s): rate {g['rate_hz']} Hz, latency p50 "
            f"{g['latency_p50_ms']} ms / p95 {g['latency_p95_ms']} ms / max "
            f"{g['latency_max_ms']} ms, {g['kB_per_s_per_viewer']} kB/s per viewer, "
            f"web process CPU {g['web_process_cpu_percent']} %"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_viz_benchmark(run_viz_benchmark()))
