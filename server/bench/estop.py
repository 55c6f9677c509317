"""``telerehab bench estop``: press E-STOP to ``stopped`` with the 3D view open, in Chromium.

One service in this process (temporary SQLite, real control workers) and one headless
Chromium (Debian's ``/usr/bin/chromium`` through the playwright package, software WebGL).
Each run starts a new real-time session (simulated humans), opens its session page and
waits until the therapist 3D view shows the running episode, lets it render for a few
seconds, then moves the mouse onto EMERGENCY STOP and presses it, as a person would.
Measured from the moment the input is sent to the browser [ms]:

* ``server``: the session's runner has the e-stop (its shared-memory flag is set);
* ``sent``: the page says "E-STOP sent" (the acknowledgement);
* ``stopped``: the page shows the server's confirmation.

Modes, interleaved run by run so that they share the machine's load: ``paced`` (the page as
shipped: the view's frames paced by the main thread's lag), ``unpaced`` (the view's own
requestAnimationFrame restored: every frame rendered) and ``hidden`` (no 3D view). Reports
p50/p95 per mode and the load average; figures from a busy machine are provisional.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from server.bench.local import local_service, login, start_realtime_session, wait_for_episode

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--no-first-run"]
PASSWORD = "bench-estop-password"
MODES = ("paced", "unpaced", "hidden")
SETTLE = 3.0  # [s] the view renders this long before the press
VIEW_READY = "() => !!window.__viserMutable && !document.body.innerText.includes('Connecting')"
WATCH_ACK = """() => { window.__ack = {}; const el = document.getElementById('safety-ack');
  new MutationObserver(() => { const k = el.dataset.kind;
    if (k && !window.__ack[k]) window.__ack[k] = performance.timeOrigin + performance.now(); })
  .observe(el, { attributes: true, childList: true, characterData: true, subtree: true }); }"""
UNPACE = """() => { const w = document.getElementById('therapist-view').contentWindow;
  if (w.__telerehabNativeRaf) w.requestAnimationFrame = w.__telerehabNativeRaf; }"""


@contextmanager
def _browser() -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # a dev dependency: not in a production install
        raise RuntimeError(
            "bench estop needs the playwright package (uv sync installs it with the dev group)"
        ) from exc
    if not CHROMIUM.exists():
        raise RuntimeError(f"bench estop needs Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            yield browser
        finally:
            browser.close()


@contextmanager
def _world() -> Iterator[tuple[str, Any, Any, Any]]:
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_service(Path(tmp), "estop", PASSWORD) as (base, app),
        _browser() as browser,
    ):
        client, _ = login(base, "estop", PASSWORD)
        yield base, app, client, browser


class FlagWatch(threading.Thread):
    """Notes the wall time [s] when the session's e-stop flag is first seen set."""

    def __init__(self, app: Any, session_id: int) -> None:
        super().__init__(daemon=True)
        self.driver = app.state.runner.drivers[session_id]
        self.seen: float | None = None
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set() and self.seen is None:
            if self.driver.flag("estop"):
                self.seen = time.time()
            time.sleep(0.001)

    def stop(self) -> None:
        self._halt.set()
        self.join(2.0)


def _log_in(page: Any, base: str) -> None:
    page.goto(f"{base}/app/")
    page.fill("#username", "estop")
    page.fill("#password", PASSWORD)
    page.click("form.login button[type=submit]")
    page.wait_for_selector("#sessions-title", timeout=60_000)


def _open(page: Any, base: str, app: Any, session_id: int, mode: str) -> None:
    page.evaluate(
        f"localStorage.setItem('telerehab.viewer', '{'off' if mode == 'hidden' else 'on'}')"
    )
    page.goto(f"{base}/app/#/session/{session_id}")
    page.wait_for_selector("#safety-estop:not([disabled])", timeout=60_000)
    if mode != "hidden":
        frame = page.wait_for_selector("#therapist-view", timeout=60_000).content_frame()
        frame.wait_for_function(VIEW_READY, timeout=120_000)
        if mode == "unpaced":
            page.evaluate(UNPACE)
    wait_for_episode(app, session_id)
    page.evaluate(WATCH_ACK)
    time.sleep(SETTLE)


def _press(page: Any, app: Any, session_id: int) -> dict[str, float]:
    """Move onto E-STOP and press it; the three delays [ms] from the moment of the input."""
    box = page.locator("#safety-estop").bounding_box()
    watch = FlagWatch(app, session_id)
    watch.start()
    t0 = time.time()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.up()
    page.wait_for_function("() => window.__ack && window.__ack.done", timeout=60_000)
    ack = page.evaluate("() => window.__ack")
    watch.stop()
    server = (watch.seen or float("nan")) - t0
    return {
        "server": 1e3 * server,
        "sent": ack["sent"] - 1e3 * t0,
        "stopped": ack["done"] - 1e3 * t0,
    }


def _one_run(
    base: str, app: Any, client: Any, browser: Any, patient: int, mode: str
) -> dict[str, float]:
    session_id = start_realtime_session(client, patient, episodes=3)
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    try:
        _log_in(page, base)
        _open(page, base, app, session_id, mode)
        return _press(page, app, session_id)
    finally:
        page.close()
        client.post(f"/api/sessions/{session_id}/stop")


def _stats(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return {
        "p50": round(float(np.quantile(arr, 0.5)), 1),
        "p95": round(float(np.quantile(arr, 0.95)), 1),
        "max": round(float(arr.max()), 1),
    }


def run_estop_benchmark(runs: int = 5, modes: tuple[str, ...] = MODES) -> dict[str, Any]:
    """``runs`` presses per mode, interleaved; p50/p95/max per mode and quantity [ms]."""
    unknown = [m for m in modes if m not in MODES]
    if unknown:
        raise ValueError(f"unknown modes {unknown}; known: {', '.join(MODES)}")
    samples: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
    load = os.getloadavg()
    with _world() as (base, app, client, browser):
        patient = client.post("/api/patients", json={"code": "BENCH-ESTOP"}).json()["id"]
        for _ in range(runs):
            for mode in modes:
                samples[mode].append(_one_run(base, app, client, browser, patient, mode))
    result: dict[str, Any] = {"runs": runs, "load_before": [round(v, 2) for v in load]}
    result["load_after"] = [round(v, 2) for v in os.getloadavg()]
    for mode, rows in samples.items():
        result[mode] = {k: _stats([r[k] for r in rows]) for k in ("server", "sent", "stopped")}
    return result


def format_estop_benchmark(result: dict[str, Any]) -> str:
    """The figures as a small table."""
    lines = [
        f"E-STOP press -> stopped, headless Chromium (software WebGL), {result['runs']} runs "
        f"per mode; load average {result['load_before']} -> {result['load_after']}",
        f"{'mode':<9} {'what':<8} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8}",
    ]
    for mode in MODES:
        for what, s in result.get(mode, {}).items():
            lines.append(f"{mode:<9} {what:<8} {s['p50']:>8} {s['p95']:>8} {s['max']:>8}")
    lines.append(
        "server: the runner has the e-stop; sent: the page acknowledges; stopped: confirmed"
    )
    return "\n".join(lines)
