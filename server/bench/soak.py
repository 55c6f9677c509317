"""``telerehab bench soak --minutes M``: a real server under a steady load, watched for growth.

One ``telerehab serve`` process (its own SQLite database in a temporary folder) runs
``lanes`` (16) real-time sessions at once, back to back: each lane starts a one-repetition
session (10 s episode, simulated humans), waits for its end and starts the next. ``clients``
(32) WebSocket clients follow the lanes, half on the live stream
(``/api/sessions/{id}/live``), half on the therapist's 3D view through the proxy
(``/viz/{id}/therapist``), and reconnect to each lane's next session. Every ``interval``
seconds (60) one row is printed: overruns of the episodes that ended in it (mean and worst
episode), open file descriptors and resident memory of the server and its control workers,
and the ``/api/health`` latency (median of ``HEALTH_PROBES`` requests).

Growth without bound, the verdict: a least-squares slope per minute over the second half of
the rows (the first half is warm-up: workers spawn, caches fill) above ``LIMITS`` for any
series (FDs, RSS, health latency, worst-episode overruns). At least ``MIN_ROWS`` rows over
``MIN_MINUTES`` minutes are needed to judge; shorter runs are reported as "not judged"
(and do not fail). A leak of the kind
this guards against (three descriptors and ~2 MB per session, ~60 sessions a minute) is
two orders of magnitude above these bounds.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.bench import cpu
from server.bench.local import login, start_realtime_session

USER, PASSWORD = "soak", "bench-soak-password"
CHEAP = {  # the soak measures the control loop and the streams, not password hashing
    "TELEREHAB_ARGON2_TIME_COST": "1",
    "TELEREHAB_ARGON2_MEMORY_COST": "1024",
    "TELEREHAB_ARGON2_PARALLELISM": "1",
    "TELEREHAB_LOG_LEVEL": "WARNING",
}
HEALTH_PROBES = 5
MIN_ROWS = 4
MIN_MINUTES = 4.0  # [min] shorter runs are mostly warm-up: reported, not judged
#: growth per minute over the second half that counts as "without bound"
LIMITS: dict[str, float] = {
    "fds": 2.0,  # [1/min]
    "rss_mb": 10.0,  # [MB/min]
    "health_ms": 5.0,  # [ms/min]
    "overrun_worst_pct": 0.2,  # [percentage points/min]
}
FINAL = ("completed", "stopped", "faulted", "interrupted")


@dataclass
class Lanes:
    """The current session of each lane and the overruns of the episodes that ended."""

    current: list[int | None]
    ended: list[tuple[float, float, str]] = field(default_factory=list)  # (t, fraction, status)
    #: when each running session was started (time.monotonic(), comparable with the
    #: workers' episode clocks) and, per ended session, (to its episode, after it) [s]
    started: dict[int, float] = field(default_factory=dict)
    spans: list[tuple[float, float]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop: threading.Event = field(default_factory=threading.Event)

    def take_ended(self) -> list[tuple[float, float, str]]:
        with self.lock:
            out, self.ended = self.ended, []
        return out

    def take_spans(self) -> list[tuple[float, float]]:
        with self.lock:
            out, self.spans = self.spans, []
        return out


@dataclass
class ClientCounts:
    """What the WebSocket clients did (read by the sampler)."""

    connects: int = 0
    messages: int = 0
    errors: int = 0
    closed: dict[str, int] = field(default_factory=dict)  # "kind code" -> closes by the server
    #: "kind why" -> failed connections: an HTTP refusal of the handshake (its status), a
    #: timeout or a socket error
    refused: dict[str, int] = field(default_factory=dict)


def growth_per_minute(times: Sequence[float], values: Sequence[float]) -> float:
    """Least-squares slope of ``values`` over ``times`` [s], per minute, on the second half."""
    half = len(times) // 2
    t, v = np.asarray(times[half:], float), np.asarray(values[half:], float)
    if len(t) < 2 or np.ptp(t) == 0:
        return 0.0
    return float(np.polyfit(t / 60.0, v, 1)[0])


def verdict(rows: Sequence[dict[str, float]]) -> dict[str, Any]:
    """Per series its growth per minute and whether it stays within ``LIMITS``; ``passed``
    is None with fewer than ``MIN_ROWS`` rows (not judged)."""
    times = [r["t_s"] for r in rows]
    growth = {
        key: growth_per_minute(times, [r[key] for r in rows if key in r])
        for key in LIMITS
        if all(key in r for r in rows)
    }
    unbounded = sorted(k for k, g in growth.items() if g > LIMITS[k])
    judged = len(rows) >= MIN_ROWS and times[-1] >= 60.0 * MIN_MINUTES
    return {
        "growth_per_minute": {k: round(g, 3) for k, g in growth.items()},
        "limits_per_minute": dict(LIMITS),
        "unbounded": unbounded if judged else [],
        "passed": (not unbounded) if judged else None,
    }


# --------------------------------------------------------------------------- the server
def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _cli(data_dir: Path, *args: str, stdin: str | None = None) -> None:
    command = [sys.executable, "-m", "server.cli", *args[:1], "--data-dir", str(data_dir)]
    env = {**os.environ, **CHEAP}
    subprocess.run(
        [*command, *args[1:]], input=stdin, text=True, env=env, check=True, capture_output=True
    )


@contextmanager
def serving(data_dir: Path) -> Iterator[tuple[subprocess.Popen[bytes], str]]:
    """``telerehab serve`` in a subprocess with one therapist; yields it and its base URL."""
    _cli(data_dir, "users", "add", "--username", USER, "--role", "therapist",
         "--password-stdin", stdin=PASSWORD)  # fmt: skip
    port = _free_port()
    command = [sys.executable, "-m", "server.cli", "serve", "--port", str(port)]
    with (data_dir / "serve.log").open("wb") as sink:
        server = subprocess.Popen(
            [*command, "--data-dir", str(data_dir)],
            env={**os.environ, **CHEAP},
            stdout=sink,
            stderr=subprocess.STDOUT,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        _wait_up(server, base)
        yield server, base
    finally:
        server.terminate()
        try:
            server.wait(60)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(30)


def _wait_up(server: subprocess.Popen[bytes], base: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        if server.poll() is not None:
            raise RuntimeError("the server exited at start-up (see serve.log)")
        try:
            httpx.get(f"{base}/api/health", timeout=5).raise_for_status()
            return
        except httpx.HTTPError:
            if time.monotonic() > deadline:
                raise RuntimeError("the server did not start in time") from None
            time.sleep(0.2)


# --------------------------------------------------------------------------- measurements
def _fds_and_rss(pid: int) -> tuple[int, float]:
    """Open descriptors and resident memory [MB] of ``pid`` and its children."""
    fds, rss_kb = 0, 0
    for proc in cpu.process_tree(pid):
        try:
            fds += len(os.listdir(f"/proc/{proc}/fd"))
            status = Path(f"/proc/{proc}/status").read_text()
        except OSError:
            continue  # a worker exiting between the listing and the read
        rss_kb += next((int(x.split()[1]) for x in status.splitlines() if "VmRSS" in x), 0)
    return fds, rss_kb / 1e3


def _health_ms(client: httpx.Client) -> float:
    times = []
    for _ in range(HEALTH_PROBES):
        start = time.perf_counter()
        client.get("/api/health").raise_for_status()
        times.append(1e3 * (time.perf_counter() - start))
    return statistics.median(times)


# --------------------------------------------------------------------------- the load
def _drive_lanes(base: str, lanes: Lanes, poll: float = 1.0) -> None:
    """Keep every lane running a session, one after the other, until ``lanes.stop``."""
    client, _ = login(base, USER, PASSWORD)
    with client:
        patient = int(client.post("/api/patients", json={"code": "SOAK"}).json()["id"])
        while not lanes.stop.is_set():
            for lane, sid in enumerate(lanes.current):
                if sid is None or _ended(client, sid, lanes):
                    lanes.current[lane] = new = _start(client, patient)
                    if new is not None:
                        lanes.started[new] = time.monotonic()
            lanes.stop.wait(poll)


def _start(client: httpx.Client, patient: int) -> int | None:
    try:
        return start_realtime_session(client, patient)
    except httpx.HTTPError:
        return None  # refused (e.g. no capacity yet): the lane tries again next poll


def _ended(client: httpx.Client, sid: int, lanes: Lanes) -> bool:
    """True once ``sid`` ended, with its episodes' overrun fractions noted."""
    session = client.get(f"/api/sessions/{sid}").json()
    if session["status"] not in FINAL:
        return False
    status = session["status"]
    if status != "completed":  # with the reason: "faulted (worker_died)"
        status = f"{status} ({session.get('status_reason_code')})"
    iterations = client.get(f"/api/sessions/{sid}/metrics").json()["iterations"]
    now = time.monotonic()
    started = lanes.started.pop(sid, None)
    with lanes.lock:
        for ep in (e for it in iterations for e in it["episodes"]):
            meta = (ep.get("metrics") or {}).get("meta", {})
            overruns = meta.get("overruns", 0)
            lanes.ended.append((now, overruns / max(ep["n_samples"], 1), status))
            if started is not None and meta.get("started_monotonic", 0.0) > 0.0:
                to_episode = meta["started_monotonic"] - started
                lanes.spans.append((to_episode, now - meta.get("ended_monotonic", now)))
        if not iterations or not any(it["episodes"] for it in iterations):
            lanes.ended.append((now, 0.0, status))  # ended without a stored episode
    return True


def _follow(base: str, token: str, lanes: Lanes, counts: ClientCounts, n: int) -> None:
    """``n`` WebSocket clients, half live streams, half 3D views, until ``lanes.stop``."""
    ws_base = base.replace("http", "ws")

    def url(i: int, sid: int) -> str:
        path = f"/api/sessions/{sid}/live" if i < n // 2 else f"/viz/{sid}/therapist"
        return f"{ws_base}{path}?token={token}"

    async def main() -> None:
        await asyncio.gather(*(_one_client(url, i, lanes, counts) for i in range(n)))

    asyncio.run(main())


async def _one_client(
    url: Callable[[int, int], str], i: int, lanes: Lanes, counts: ClientCounts
) -> None:
    """Follow lane ``i`` (modulo the lanes): one connection per session it runs."""
    lane = i % len(lanes.current)
    while not lanes.stop.is_set():
        sid = lanes.current[lane]
        if sid is not None:
            await _watch_session(url(i, sid), (lane, sid), lanes, counts)
        await asyncio.sleep(0.5)


async def _watch_session(
    url: str, following: tuple[int, int], lanes: Lanes, counts: ClientCounts
) -> None:
    """One connection to ``url`` until the lane ``following`` = (lane, session) moves on."""
    lane, sid = following

    def done() -> bool:
        return lanes.stop.is_set() or lanes.current[lane] != sid

    import websockets

    from web import SUBPROTOCOL

    try:
        async with websockets.connect(
            url,
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            max_size=None,
            open_timeout=15,
        ) as ws:
            counts.connects += 1
            await _receive(ws, done, counts)
    except websockets.ConnectionClosed as exc:  # e.g. the session ended
        key = f"{'live' if '/live' in url else 'view'} {exc.rcvd.code if exc.rcvd else None}"
        counts.closed[key] = counts.closed.get(key, 0) + 1
    except (OSError, TimeoutError, websockets.InvalidHandshake) as exc:
        counts.errors += 1
        key = f"{'live' if '/live' in url else 'view'} {_refusal(exc)}"
        counts.refused[key] = counts.refused.get(key, 0) + 1


def _refusal(exc: BaseException) -> str:
    """Why a connection failed, in a word: the handshake's HTTP status, or the error."""
    response = getattr(exc, "response", None)
    status = getattr(response, "status_code", None)
    return f"HTTP {status}" if status is not None else type(exc).__name__


async def _receive(ws: Any, done: Callable[[], bool], counts: ClientCounts) -> None:
    while not done():
        try:
            await asyncio.wait_for(ws.recv(), timeout=1.0)
            counts.messages += 1
        except TimeoutError:
            continue


# --------------------------------------------------------------------------- the run
def run_soak(
    minutes: float,
    *,
    lanes: int = 16,
    clients: int = 32,
    interval: float = 60.0,
    report: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Soak a real server for ``minutes``; rows every ``interval`` [s] and the verdict."""
    state, counts = Lanes([None] * lanes), ClientCounts()
    with tempfile.TemporaryDirectory() as tmp, serving(Path(tmp)) as (server, base):
        client, token = login(base, USER, PASSWORD)
        threads = [
            threading.Thread(target=_drive_lanes, args=(base, state), daemon=True),
            threading.Thread(
                target=_follow, args=(base, token, state, counts, clients), daemon=True
            ),
        ]
        for thread in threads:
            thread.start()
        try:
            rows = _sample(server.pid, client, state, counts, minutes * 60.0, interval, report)
        finally:
            state.stop.set()
            for thread in threads:
                thread.join(60)
        load = os.getloadavg()
    result: dict[str, Any] = {"minutes": minutes, "lanes": lanes, "clients": clients}
    result.update(
        interval_s=interval,
        rows=rows,
        server_closes=dict(counts.closed),
        client_refusals=dict(counts.refused),
    )
    result.update(verdict(rows))
    return {**result, "load_1_5_15": [round(x, 2) for x in load]}


def _sample(
    pid: int,
    client: httpx.Client,
    lanes: Lanes,
    counts: ClientCounts,
    seconds: float,
    interval: float,
    report: Callable[[dict[str, Any]], None] | None,
) -> list[dict[str, Any]]:
    start, rows, seen = time.monotonic(), [], ClientCounts()
    before = cpu.sample(pid)
    for k in range(1, max(1, round(seconds / interval)) + 1):  # whole rows only
        time.sleep(max(0.0, start + k * interval - time.monotonic()))
        now = cpu.sample(pid)
        used, before = cpu.share(before, now, interval), now
        ended, spans = lanes.take_ended(), lanes.take_spans()
        fractions = [f for _, f, _ in ended]
        fds, rss = _fds_and_rss(pid)
        row = {
            "t_s": round(time.monotonic() - start, 1),
            "episodes": len(ended),
            "not_completed": sum(status != "completed" for *_, status in ended),
            "not_completed_why": sorted({st for *_, st in ended if st != "completed"}),
            "overrun_mean_pct": round(100 * statistics.fmean(fractions), 3) if ended else 0.0,
            "overrun_worst_pct": round(100 * max(fractions), 3) if ended else 0.0,
            "fds": fds,
            "rss_mb": round(rss, 1),
            "health_ms": round(_health_ms(client), 2),
            "connects": counts.connects - seen.connects,
            "messages": counts.messages - seen.messages,
            "client_errors": counts.errors - seen.errors,
            "load_1min": round(os.getloadavg()[0], 2),
            "cpu_cores": dataclasses.asdict(used),
            "to_episode_s": _median([a for a, _ in spans]),
            "after_episode_s": _median([b for _, b in spans]),
        }
        seen = ClientCounts(counts.connects, counts.messages, counts.errors)
        rows.append(row)
        if report is not None:
            report(row)
    return rows


def _median(values: list[float]) -> float | None:
    return round(statistics.median(values), 1) if values else None


def format_row(row: dict[str, Any]) -> str:
    return (
        f"  t {row['t_s']:7.1f} s: {row['episodes']:3d} episodes"
        f" ({row['not_completed']} not completed{_why(row)}),"
        f" overruns mean {row['overrun_mean_pct']:.3f} %"
        f" worst {row['overrun_worst_pct']:.3f} %, FDs {row['fds']}, RSS {row['rss_mb']:.0f} MB,"
        f" /api/health {row['health_ms']:.1f} ms, clients: {row['connects']} connects,"
        f" {row['messages']} messages, {row['client_errors']} errors; load {row['load_1min']},"
        f" {cpu.CpuShare(**row['cpu_cores']).words()}; a session's start to its episode"
        f" {row['to_episode_s']} s, the episode's end to the session's end seen"
        f" {row['after_episode_s']} s (medians)"
    )


def _why(row: dict[str, Any]) -> str:
    return f": {', '.join(row['not_completed_why'])}" if row["not_completed_why"] else ""


def format_soak(result: dict[str, Any]) -> str:
    growth, limits = result["growth_per_minute"], result["limits_per_minute"]
    passed = {True: "bounded", False: "GROWS WITHOUT BOUND", None: "not judged (too short)"}
    lines = [
        f"bench soak: {result['minutes']} min, {result['lanes']} real-time sessions back to "
        f"back, {result['clients']} live/view clients, {len(result['rows'])} rows of "
        f"{result['interval_s']} s (printed above)",
        f"  closed by the server (client kind, code): {result['server_closes']}",
        f"  failed connections (client kind, why): {result['client_refusals']}",
        "  growth per minute over the second half (limit): "
        + ", ".join(f"{k} {growth[k]:+.3f} ({limits[k]})" for k in growth),
        f"  verdict: {passed[result['passed']]}"
        + (f" ({', '.join(result['unbounded'])})" if result["unbounded"] else "")
        + f"; load (1/5/15 min) {result['load_1_5_15']}",
    ]
    return "\n".join(lines)
