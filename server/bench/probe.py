"""A raw viser client that measures a view's stream: update rate, latency and bandwidth.

Latency uses the view's hidden probe node (``/probe``): each publish sets its x position to
the server's ``time.perf_counter()`` modulo ``PROBE_PERIOD``; the receiver computes
``(perf_counter() - x) % PROBE_PERIOD`` on arrival (same machine, same monotonic clock).
Update rate counts probe updates per second; bandwidth counts every byte received.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import websockets

from server.bench.wire import decode_window, positions
from web import SUBPROTOCOL
from web.views import PROBE_NODE, PROBE_PERIOD


@dataclass(frozen=True)
class StreamStats:
    """What one raw client saw in ``seconds`` of streaming."""

    seconds: float
    updates: int  # probe updates received
    windows: int  # WebSocket messages received
    bytes: int
    latencies: tuple[float, ...]  # [s] one per probe update

    @property
    def rate(self) -> float:
        """Probe updates per second [Hz]."""
        return self.updates / self.seconds

    @property
    def bandwidth(self) -> float:
        """Received bytes per second [B/s]."""
        return self.bytes / self.seconds

    def latency(self, q: float) -> float:
        """Latency quantile ``q`` in [0, 1] [s] (nan without samples)."""
        return float(np.quantile(self.latencies, q)) if self.latencies else float("nan")

    def summary(self) -> dict[str, float]:
        return {
            "rate_hz": round(self.rate, 1),
            "latency_p50_ms": round(1e3 * self.latency(0.5), 2),
            "latency_p95_ms": round(1e3 * self.latency(0.95), 2),
            "kB_per_s": round(self.bandwidth / 1e3, 1),
            "updates": self.updates,
        }


async def watch(
    url: str,
    seconds: float,
    *,
    headers: dict[str, str] | None = None,
    origin: str | None = None,
    warmup: float = 1.0,
) -> StreamStats:
    """Connect to ``url`` (viser or the proxy), skip ``warmup`` s, then measure ``seconds``."""
    async with websockets.connect(
        url,
        subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
        additional_headers=headers or {},
        origin=origin,  # type: ignore[arg-type]
        max_size=None,
        compression=None,
        open_timeout=15,
    ) as ws:
        await _drain(ws, warmup)
        return await _measure(ws, seconds)


async def _drain(ws: Any, seconds: float) -> None:
    end = time.perf_counter() + seconds
    while (left := end - time.perf_counter()) > 0:
        try:
            await asyncio.wait_for(ws.recv(), timeout=left)
        except TimeoutError:
            return


async def _measure(ws: Any, seconds: float) -> StreamStats:
    start = time.perf_counter()
    end, latencies, windows, size = start + seconds, [], 0, 0
    while (left := end - time.perf_counter()) > 0:
        try:
            raw = await asyncio.wait_for(ws.recv(), timeout=left)
        except TimeoutError:
            break
        now = time.perf_counter()
        if not isinstance(raw, bytes):
            continue
        windows, size = windows + 1, size + len(raw)
        for x, _, _ in positions(decode_window(raw), PROBE_NODE):
            latencies.append((now - x) % PROBE_PERIOD)
    return StreamStats(seconds, len(latencies), windows, size, tuple(latencies))


def watch_many(url: str, seconds: float, clients: int, **kwargs: Any) -> list[StreamStats]:
    """``clients`` raw clients at once, in a fresh event loop (call from a plain thread)."""

    async def run() -> list[StreamStats]:
        return list(await asyncio.gather(*(watch(url, seconds, **kwargs) for _ in range(clients))))

    return asyncio.run(run())
