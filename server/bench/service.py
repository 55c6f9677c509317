"""Service benchmarks (``telerehab bench live|sessions``), measured in one run each.

* ``live``: latency from the worker's state sample (its ``time.monotonic()`` stamp, a
  system-wide clock) to the WebSocket frame's arrival at each of ``clients`` clients, during a
  ``realtime`` episode; p50/p95 [ms] and delivered rate [Hz] per client.
* ``sessions``: N concurrent ``realtime`` sessions with simulated humans; the fraction of
  1 kHz steps that overran their deadline (from each episode's stored counters), for
  increasing N: the mean over all episodes and the worst episode, with the machine's load
  average (1 min) before and after each N and how the sessions were spread over the
  control workers; the largest N with <= 1 % overruns in every episode.
The service runs in this process on an embedded SQLite database in a temporary folder.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path
from typing import Any

import httpx

from control.record import EpisodeMeta
from server.bench import cpu
from server.bench.local import login, start_realtime_session, wait_for_episode

PASSWORD = "bench-password-123"


@contextmanager
def _service(tmp: Path) -> Iterator[tuple[str, Any]]:
    from server.bench.local import local_service

    with local_service(tmp, "bench", PASSWORD) as (base, app):
        yield base, app


def _client(base: str) -> tuple[httpx.Client, str]:
    return login(base, "bench", PASSWORD)


def _start_session(client: httpx.Client, patient: int) -> int:
    return start_realtime_session(client, patient)


def _wait_episode(app: Any, sid: int) -> None:
    wait_for_episode(app, sid)


# --------------------------------------------------------------------------- live latency
def run_live_benchmark(clients: int = 4, seconds: float = 5.0) -> dict[str, Any]:
    """p50/p95 latency [ms] and rate [Hz] of the live stream with ``clients`` viewers."""
    with tempfile.TemporaryDirectory() as tmp, _service(Path(tmp)) as (base, app):
        client, token = _client(base)
        patient = int(client.post("/api/patients", json={"code": "BENCH"}).json()["id"])
        sid = _start_session(client, patient)
        _wait_episode(app, sid)
        url = base.replace("http", "ws") + f"/api/sessions/{sid}/live?token={token}"
        results = _run_clients(url, clients, seconds)
    latencies = sorted(x for r in results for x in r["latencies"])
    return {
        "clients": clients,
        "seconds": seconds,
        "frames": len(latencies),
        "latency_p50_ms": 1000 * _quantile(latencies, 0.50),
        "latency_p95_ms": 1000 * _quantile(latencies, 0.95),
        "rate_hz_per_client": [round(r["rate"], 1) for r in results],
    }


def _quantile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    return values[min(len(values) - 1, int(q * len(values)))]


def _run_clients(url: str, n: int, seconds: float) -> list[dict[str, Any]]:
    async def one() -> dict[str, Any]:
        import websockets

        lat: list[float] = []
        async with websockets.connect(url) as ws:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                frame = json.loads(await ws.recv())
                if frame.get("phase") == "episode" and frame.get("sample_time"):
                    lat.append(time.monotonic() - frame["sample_time"])
        return {"latencies": lat, "rate": len(lat) / seconds}

    async def main() -> list[dict[str, Any]]:
        return list(await asyncio.gather(*(one() for _ in range(n))))

    out: list[list[dict[str, Any]]] = []
    thread = threading.Thread(target=lambda: out.append(asyncio.run(main())))
    thread.start()
    thread.join(seconds + 60)
    return out[0]


def format_live_benchmark(r: dict[str, Any]) -> str:
    return (
        f"bench live: {r['clients']} clients, {r['frames']} frames in {r['seconds']} s\n"
        f"  worker sample -> WebSocket frame latency p50 {r['latency_p50_ms']:.1f} ms, "
        f"p95 {r['latency_p95_ms']:.1f} ms\n  rate per client [Hz]: {r['rate_hz_per_client']}"
    )


# --------------------------------------------------------------------------- concurrency
def run_sessions_benchmark(counts: tuple[int, ...] = (4, 8, 12, 16, 20)) -> dict[str, Any]:
    """Overrun fraction of N concurrent realtime sessions for each N in ``counts``."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp, _service(Path(tmp)) as (base, app):
        client, _ = _client(base)
        patient = int(client.post("/api/patients", json={"code": "LOAD"}).json()["id"])
        for n in counts:
            rows.append(_one_load(client, app, patient, n))
    strict = [r["sessions"] for r in rows if r["overrun_fraction_max"] <= 0.01 and r["completed"]]
    overall = [r["sessions"] for r in rows if r["overrun_fraction_mean"] <= 0.01 and r["completed"]]
    return {
        "rows": rows,
        "max_sessions_every_episode_within_1pct": max(strict) if strict else 0,
        "max_sessions_overall_within_1pct": max(overall) if overall else 0,
    }


def _one_load(client: httpx.Client, app: Any, patient: int, n: int) -> dict[str, Any]:
    """Start N sessions held paused until each has its start state, then release them
    together (so start-up does not overlap the measured episodes)."""
    start, load_before = time.monotonic(), os.getloadavg()[0]
    sids = []
    for _ in range(n):
        sid = _start_session(client, patient)
        client.post(f"/api/sessions/{sid}/pause").raise_for_status()
        sids.append(sid)
    _wait_workers(app, sids)
    spread = [w["sessions"] for w in app.state.runner.workers().get("realtime", [])]
    released, cpu_before = time.monotonic(), cpu.sample(os.getpid())
    for sid in sids:
        client.post(f"/api/sessions/{sid}/resume").raise_for_status()
    while any(client.get(f"/api/sessions/{s}").json()["status"] == "running" for s in sids):
        time.sleep(0.5)
    used = cpu.share(cpu_before, cpu.sample(os.getpid()), time.monotonic() - released)
    row = _overruns(client, sids)
    row.update(
        sessions=n,
        wall_s=round(time.monotonic() - start, 1),
        load_1min_before=round(load_before, 2),
        load_1min_after=round(os.getloadavg()[0], 2),
        sessions_per_worker=spread,
        cpu_cores=dataclasses.asdict(used),
    )
    return row


def _overruns(client: httpx.Client, sids: list[int]) -> dict[str, Any]:
    """Overrun fractions of the sessions' stored episodes (mean, worst) and their overlap."""
    fractions, spans, completed = [], [], True
    histograms: list[tuple[int, ...]] = []
    for sid in sids:
        completed &= client.get(f"/api/sessions/{sid}").json()["status"] == "completed"
        episodes = client.get(f"/api/sessions/{sid}/metrics").json()["iterations"]
        for it in episodes:
            for ep in it["episodes"]:
                meta = _episode_meta(ep["metrics"]["meta"])
                fractions.append(meta.overruns / ep["n_samples"])
                if meta.overrun_histogram_s:
                    histograms.append(meta.overrun_histogram_s)
                spans.append((meta.started_monotonic, meta.ended_monotonic))
    overlap = min(e for _, e in spans) - max(s for s, _ in spans) if spans else 0.0
    return {
        "completed": completed,
        "overrun_fraction_mean": statistics.fmean(fractions) if fractions else float("nan"),
        "overrun_fraction_max": max(fractions) if fractions else float("nan"),
        "all_running_together_s": round(max(overlap, 0.0), 2),
        "overruns_per_second_of_episode": [
            int(sum(h[i] for h in histograms if i < len(h))) for i in range(11)
        ],
    }


def _episode_meta(stored: dict[str, Any]) -> EpisodeMeta:
    """The loop's meta of a stored episode (without the worker's ``limit_*`` keys)."""
    known = {f.name for f in fields(EpisodeMeta)}
    return EpisodeMeta.from_json({k: v for k, v in stored.items() if k in known})


def _wait_workers(app: Any, sids: list[int], timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    drivers = app.state.runner.drivers
    while not all(s in drivers and drivers[s].worker_ready.is_set() for s in sids):
        if time.monotonic() > deadline:
            raise RuntimeError("control workers did not start in time")
        time.sleep(0.2)


def format_sessions_benchmark(r: dict[str, Any]) -> str:
    lines = ["bench sessions: concurrent realtime sessions (10 s episodes, simulated humans)"]
    for row in r["rows"]:
        lines.append(
            f"  {row['sessions']:3d} sessions: overruns mean "
            f"{100 * row['overrun_fraction_mean']:.3f} %,"
            f" worst episode {100 * row['overrun_fraction_max']:.3f} %,"
            f" completed {row['completed']}, all {row['sessions']} episodes overlapped for"
            f" {row['all_running_together_s']} s, wall {row['wall_s']} s, load (1 min)"
            f" {row['load_1min_before']} -> {row['load_1min_after']}, sessions per worker"
            f" {row['sessions_per_worker']}, {cpu.CpuShare(**row['cpu_cores']).words()}"
        )
    lines.append(
        "  largest count with <= 1 % overruns: every episode "
        f"{r['max_sessions_every_episode_within_1pct']}, over all steps "
        f"{r['max_sessions_overall_within_1pct']}"
    )
    return "\n".join(lines)
