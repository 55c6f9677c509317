"""``telerehab bench link``: a drag through a delaying link, with and without the correction.

One service in this process (temporary SQLite, real control workers). Per one-way delay
(default 0, 50, 150 ms, no jitter) one ``realtime`` session with a browser therapist
(``proposed``, one 10 s episode) is reached through the TCP delay proxy
(:mod:`server.bench.netproxy`). A scripted therapist watches the live frames through the
proxy and, when the frame it sees reaches each trigger time, pushes 20 N for 0.6 s (every
message echoes the frame on its screen, as the therapist's page does) and lets go. Meanwhile a
raw viser client watches the therapist's 3D view through the same proxy (latency p50/p95:
publisher ``perf_counter`` to arrival, one machine).

From the stored episode record, Algorithm 1's force-event detection gives each push's
via-point onset twice: as the worker received it (no correction) and moved back by the view
age the worker recorded (the service's ``age_corrected`` policy). The *time error* of a push
is its onset, counted from the sample time on the therapist's screen when the push began,
minus the same for the same push at the smallest delay (the "same drag without delay"), for
each policy. (A loaded machine can make the frames on screen jump past a trigger: counting
from the frame actually shown keeps that out of the error.) Figures are provisional: the
machine's load is reported with them.
"""

from __future__ import annotations

import asyncio
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from server.bench.liveclient import LiveClient, live_client, wait_until
from server.bench.local import BENCH_TASK, login
from server.bench.netproxy import DelayProxy
from server.bench.probe import watch

PASSWORD = "bench-link-password"
TRIGGERS = (1.5, 3.0, 4.5, 6.0, 7.5)  # [s] worker sample times the therapist reacts to
PUSH, HOLD = 20.0, 0.6  # [N] along x on the therapist handle, for [s]


def run_link_benchmark(delays_ms: tuple[float, ...] = (0.0, 50.0, 150.0)) -> dict[str, Any]:
    """Per delay: push onsets (raw, corrected), view latency; errors against the first."""
    from server.bench.local import local_service

    load = os.getloadavg()
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_service(Path(tmp), "link", PASSWORD) as (base, app),
    ):
        client, token = login(base, "link", PASSWORD)
        patient = client.post("/api/patients", json={"code": "BENCH-LINK"}).json()["id"]
        runs = [_one_delay(base, app, client, token, patient, d / 1e3) for d in delays_ms]
    return {
        "load_before": [round(x, 2) for x in load],
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "triggers_s": list(TRIGGERS),
        "runs": runs,
        "errors": _errors(runs),
    }


def _one_delay(
    base: str, app: Any, client: Any, token: str, patient: int, delay: float
) -> dict[str, Any]:
    body = {
        "patient_id": patient,
        "task": BENCH_TASK,
        "method": "proposed",
        "stage": 1,
        "patient": {"kind": "simulated", "seed": 1},
        "therapist": {"kind": "browser"},
        "iterations": 1,
        "episodes": 1,
        "pace": "realtime",
    }
    sid = int(client.post("/api/sessions", json=body).json()["id"])
    client.post(f"/api/sessions/{sid}/start").raise_for_status()
    port = int(base.rsplit(":", 1)[1])
    with DelayProxy(port, delay=delay) as proxy:
        view = asyncio.run(_drive(proxy.port, sid, token))
    raw, corrected = _onsets(app, sid)
    onsets = {"onset_raw_s": raw, "onset_corrected_s": corrected}
    return {"delay_ms": round(1e3 * delay, 1), **onsets, **view}


async def _drive(port: int, sid: int, token: str) -> dict[str, Any]:
    """The scripted therapist and the view watcher, both through the proxy on ``port``."""
    origin = f"http://127.0.0.1:{port}"
    live = f"ws://127.0.0.1:{port}/api/sessions/{sid}/live?token={token}&rate=50"
    async with live_client(live, origin) as therapist:
        ready = await wait_until(lambda: _seen(therapist) > 0.5, 120.0, step=0.05)
        if not ready:
            raise RuntimeError(f"session {sid} never showed its episode through the proxy")
        url = f"ws://127.0.0.1:{port}/viz/{sid}/therapist?token={token}"
        viewer = asyncio.create_task(watch(url, 4.0, origin=origin, warmup=0.5))
        reacted = await _scripted(therapist)
        stats = await viewer
        rtt = therapist.latest["link"]["rtt_ms"] if therapist.latest else None
    return {
        "reacted_to_s": reacted,
        "view_rate_hz": round(stats.rate, 1),
        "view_p50_ms": round(1e3 * stats.latency(0.5), 1),
        "view_p95_ms": round(1e3 * stats.latency(0.95), 1),
        "live_rtt_ms": rtt,
    }


def _seen(client: LiveClient) -> float:
    """The worker sample time of the frame the client shows (-1 outside an episode)."""
    seen = client.seen()
    return float(seen["time"]) if seen is not None else -1.0


async def _scripted(therapist: LiveClient) -> list[float]:
    """At each trigger (as seen on screen): push for HOLD, echoing the frame shown; returns
    the sample time on screen when each push began [s] (frames may jump past a trigger)."""
    loop = asyncio.get_running_loop()
    reacted = []
    for trigger in TRIGGERS:
        await wait_until(lambda t=trigger: _seen(therapist) >= t, 30.0, step=0.002)
        reacted.append(round(_seen(therapist), 4))
        end = loop.time() + HOLD
        while loop.time() < end:
            await therapist.push(PUSH, 0.0)
            await asyncio.sleep(0.02)
        await therapist.release()
    return reacted


def _onsets(app: Any, sid: int, timeout: float = 120.0) -> tuple[list[float], list[float]]:
    """Algorithm 1's event onsets in the stored record [s]: raw and age-corrected."""
    import time

    from control.record import EpisodeRecord
    from policy.sources import therapist_events
    from server.db.crud.records import load_episode_record
    from server.therapy.algorithm import policy_config
    from server.therapy.bridge import demonstration

    deadline = time.monotonic() + timeout
    while True:
        try:
            with app.state.session_factory() as db:
                arrays = load_episode_record(db, sid, 0, 0)
            break
        except LookupError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    demo = demonstration(EpisodeRecord.from_arrays(arrays))
    out = []
    for variant in ("default", "age_corrected"):
        events = therapist_events([demo], policy_config(variant))
        out.append([round(float(e.t_v), 4) for e in events])
    return out[0], out[1]


def _errors(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per delay and policy (raw, corrected): each push's onset, counted from the frame on
    screen when it began, minus the same at the first delay [ms]; mean and max |error|."""
    out = []
    for run in runs:
        row: dict[str, Any] = {"delay_ms": run["delay_ms"]}
        for key in ("raw", "corrected"):
            ref, now = _aligned(runs[0], key), _aligned(run, key)
            if ref is None or now is None:
                row[f"{key}_error_ms"] = None  # a push was missed or split: no pairing
                continue
            errors = 1e3 * (now - ref)
            row[f"{key}_error_ms"] = [round(float(e), 1) for e in errors]
            row[f"{key}_mean_abs_ms"] = round(float(np.mean(np.abs(errors))), 1)
            row[f"{key}_max_abs_ms"] = round(float(np.max(np.abs(errors))), 1)
        out.append(row)
    return out


def _aligned(run: dict[str, Any], key: str) -> np.ndarray | None:
    """Onsets minus the sample time each push reacted to [s] (None: not one per push)."""
    onsets, reacted = run[f"onset_{key}_s"], run["reacted_to_s"]
    if len(onsets) != len(reacted):
        return None
    return np.asarray(onsets) - np.asarray(reacted)


def format_link_benchmark(result: dict[str, Any]) -> str:
    """The figures as text lines."""
    lines = [f"load (1/5/15 min): before {result['load_before']}, after {result['load_after']}"]
    for run, err in zip(result["runs"], result["errors"], strict=True):
        lines.append(
            f"one-way {run['delay_ms']:>5.0f} ms: via-point time error mean/max |e| raw "
            f"{err.get('raw_mean_abs_ms')}/{err.get('raw_max_abs_ms')} ms, corrected "
            f"{err.get('corrected_mean_abs_ms')}/{err.get('corrected_max_abs_ms')} ms "
            f"(per push: raw {err.get('raw_error_ms')}, "
            f"corrected {err.get('corrected_error_ms')}); "
            f"view p50 {run['view_p50_ms']} ms, p95 {run['view_p95_ms']} ms, "
            f"{run['view_rate_hz']} Hz; live RTT {run['live_rtt_ms']} ms"
        )
    return "\n".join(lines)
