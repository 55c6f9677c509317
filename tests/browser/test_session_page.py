"""The session page and the patient page with live sessions, in Chromium (software WebGL,
one viser page at a time).

* a session that has not started shows no E-STOP to press and no live values;
* with the 3D view open: the page opens at the top, the safety bar stays on screen, the
  therapist's link is measured and shown (state, round trip) with the session's
  connections, a push on the pad shows the 10 N threshold being crossed and is listed as a
  correction, the block's corrections are then said in plain words, Esc e-stops with an
  immediate acknowledgement, and nothing live stays on screen after the stop;
* the patient page keeps its status and progress current across pause, resume and stop,
  acknowledges Stop now at once, and the blue target ball shows around the handle.
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np
import pytest

from tests.browser.conftest import keep, log_in, wait_for_nodes
from tests.web.livekit import session_body, wait_for_phase

pytestmark = [pytest.mark.browser, pytest.mark.timeout(400)]
TASK = {"corners": [[0.4, -0.15], [0.65, 0.0], [0.4, 0.15]], "duration": 6.0}  # [m], [s]
RING = """([name, r]) => {
  const m = window.__viserMutable; const o = m.nodeRefFromName[name];
  o.updateWorldMatrix(true, false); const e = o.matrixWorld.elements;
  const cam = m.camera; cam.updateMatrixWorld(); const ce = cam.matrixWorld.elements;
  const right = [ce[0], ce[1], ce[2]], up = [ce[4], ce[5], ce[6]];
  const mul = (M, v) => [0, 1, 2, 3].map(
    (k) => M[k] * v[0] + M[4 + k] * v[1] + M[8 + k] * v[2] + M[12 + k] * v[3]);
  const rect = (m.canvas || document.querySelector('canvas')).getBoundingClientRect();
  const proj = (p) => { const c = mul(cam.projectionMatrix.elements,
      mul(cam.matrixWorldInverse.elements, [...p, 1]));
    return [rect.left + (c[0] / c[3] + 1) / 2 * rect.width,
            rect.top + (1 - c[1] / c[3]) / 2 * rect.height]; };
  const c = [e[12], e[13], e[14]];
  const dirs = [[1, 0], [-1, 0], [0, 1], [0, -1],
    [0.7, 0.7], [-0.7, 0.7], [0.7, -0.7], [-0.7, -0.7]];
  return dirs.map(([a, b]) => proj([0, 1, 2].map((k) => c[k] + r * (a * right[k] + b * up[k]))));
}"""


def _start(live: Any, patient: str, **changes: Any) -> int:
    ther = live.as_user("ther")
    sid = int(
        ther.post("/api/sessions", json=session_body(live.patients[patient], **changes)).json()[
            "id"
        ]
    )
    assert ther.post(f"/api/sessions/{sid}/start").status_code == 200
    return sid


def _status(live: Any, sid: int) -> str:
    return str(live.as_user("ther").get(f"/api/sessions/{sid}").json()["status"])


def _therapist_page(browser: Any, live: Any) -> Any:
    page = browser.new_page(viewport={"width": 1280, "height": 860})
    page.errors = []  # type: ignore[attr-defined]
    page.on("pageerror", lambda exc: page.errors.append(str(exc)))
    log_in(page, live.base_url, "ther")
    page.wait_for_selector("#sessions-title")
    return page


def test_a_session_that_has_not_started_offers_no_stop_and_no_live_values(
    browser: Any, live: Any
) -> None:
    body = session_body(live.patients["P-1"], iterations=1, episodes=1)
    sid = live.as_user("ther").post("/api/sessions", json=body).json()["id"]
    page = _therapist_page(browser, live)
    try:
        page.goto(f"{live.base_url}/app/#/session/{sid}")
        page.wait_for_selector("#session-title")
        assert page.is_disabled("#safety-estop")
        assert page.is_disabled("#safety-pause")
        assert "not started" in page.inner_text("#safety-status")
        assert page.inner_text("#end-session") == "Cancel session"
        page.wait_for_selector("#live-link[data-link='not started']")
        assert page.locator("#safety-events").count() == 1  # the place for the incidents
        keep("session_not_started.png", page.screenshot())
        assert page.errors == []
    finally:
        page.close()


def _push_on_pad(page: Any, live: Any, sid: int) -> list[float]:
    """Press the pad's centre and pull to its rim; the worker's therapist force meanwhile."""
    pad = page.locator("#push-pad svg").bounding_box()
    cx, cy = pad["x"] + pad["width"] / 2, pad["y"] + pad["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    seen = []
    for k in range(1, 11):
        page.mouse.move(cx + 0.04 * k * pad["width"], cy - 0.02 * k * pad["height"], steps=2)
        time.sleep(0.12)
        frame = live.runner.frame(sid)
        seen.append(0.0 if frame is None else float(np.hypot(*frame.therapist_force)))
    return seen


def test_the_session_page_shows_the_push_the_corrections_and_stops_at_once(
    browser: Any, live: Any
) -> None:
    sid = _start(live, "P-1", therapist={"kind": "browser"}, task=TASK, iterations=2, episodes=2)
    page = _therapist_page(browser, live)
    try:
        page.goto(f"{live.base_url}/app/#/session/{sid}")
        iframe = page.wait_for_selector("#therapist-view", timeout=30_000)
        wait_for_nodes(iframe.content_frame(), ["/task/target"])
        wait_for_phase(live.runner, sid)
        assert page.evaluate("window.scrollY") == 0, "the page must open at the top"
        measured = "#link-state[data-state='good'], #link-state[data-state='degraded']"
        page.wait_for_selector(measured, timeout=15_000)  # the page answers the heartbeats
        assert " ms" in page.inner_text("#link-state"), page.inner_text("#link-state")
        page.wait_for_selector("#links li[data-role='therapist'][data-channel='dashboard']")
        forces = _push_on_pad(page, live, sid)
        assert max(forces) > 10.0, f"the pad pushed no more than {max(forces)} N"
        readout = page.inner_text("#pad-readout")
        assert "over 10 N: this push becomes a correction" in readout, readout
        page.wait_for_selector("#push-meter[data-over='true']", timeout=10_000)
        keep("session_push_pad.png", page.screenshot())
        page.mouse.up()
        page.wait_for_selector("#live-pushes:has-text('correction(s)')", timeout=10_000)
        time.sleep(0.6)
        assert float(np.hypot(*live.runner.frame(sid).therapist_force)) == 0.0

        page.wait_for_selector("#corrections table.corrections-table tbody tr", timeout=60_000)
        summary = page.inner_text("#update-summary")
        assert "correction" in summary, summary
        outcomes = page.eval_on_selector_all(
            "#corrections tbody tr", "rows => rows.map(r => r.dataset.outcome)"
        )
        assert "used" in outcomes, outcomes
        page.mouse.wheel(0, 3000)
        time.sleep(0.5)
        bar = page.locator("#safety-bar").bounding_box()
        assert 0 <= bar["y"] < 80, f"the safety bar left the screen: {bar}"
        keep("session_corrections.png", page.screenshot(full_page=True))

        assert _status(live, sid) == "running"
        page.keyboard.press("Escape")
        page.wait_for_selector("#safety-ack[data-kind]", timeout=5_000)
        assert page.inner_text("#safety-ack").startswith(("E-STOP sent", "Stopped"))
        page.wait_for_selector("#safety-ack[data-kind='done']", timeout=30_000)
        assert _status(live, sid) == "stopped"
        page.wait_for_selector("#live-ended", timeout=10_000)
        assert page.inner_text("#live-ended") == "No live values: the session is stopped."
        page.wait_for_selector("#live-link[data-link='ended']", timeout=10_000)
        assert page.is_disabled("#safety-estop")
        keep("session_stopped.png", page.screenshot())
        assert page.errors == []
    finally:
        page.close()
        live.as_user("ther").post(f"/api/sessions/{sid}/stop")


def _progress(page: Any) -> tuple[str, str, float]:
    status = page.get_attribute("#live-badge .badge", "data-status") or ""
    value = float(page.eval_on_selector("#live-progress", "el => el.value"))
    return status, page.inner_text("#progress-text"), value


def _until(page: Any, check: Any, timeout: float = 20.0) -> tuple[str, str, float]:
    deadline = time.monotonic() + timeout
    seen = _progress(page)
    while time.monotonic() < deadline:
        seen = _progress(page)
        if check(seen):
            return seen
        time.sleep(0.2)
    raise AssertionError(f"the patient page still shows {seen}")


def _blue_ring(page: Any, view: Any) -> int:
    """How many of 8 points just outside the handle (inside the target ball) look blue."""
    from PIL import Image

    box = page.locator("#patient-view").bounding_box()
    points = view.evaluate(RING, ["/task/target", 0.047])
    shot = page.screenshot(clip=box)  # the page as it is (an element screenshot scrolls)
    img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).astype(int)
    h, w = img.shape[:2]
    pixels = [img[min(h - 1, max(0, int(y))), min(w - 1, max(0, int(x)))] for x, y in points]
    return sum(int(b) > int(r) + 25 for r, _, b in pixels)


def test_the_patient_page_stays_current_across_pause_resume_and_stop(
    browser: Any, live: Any
) -> None:
    sid = _start(live, "P-2", task=TASK, iterations=1, episodes=3)
    ther = live.as_user("ther")
    context = browser.new_context(viewport={"width": 1024, "height": 760})
    page = context.new_page()
    try:
        log_in(page, live.base_url, "pat2")
        page.wait_for_url("**/app/patient", timeout=30_000)
        iframe = page.wait_for_selector("#patient-view", timeout=30_000)
        view = iframe.content_frame()
        wait_for_nodes(view, ["/task/target", "/task/patient"])
        wait_for_phase(live.runner, sid)
        first = _until(page, lambda s: s[0] == "running")
        time.sleep(1.0)
        assert page.evaluate("window.scrollY") == 0
        assert max(_blue_ring(page, view) for _ in range(3)) >= 2, "the blue ball is hidden"
        keep("patient_view_target.png", page.screenshot())
        assert ther.post(f"/api/sessions/{sid}/pause").status_code == 200
        _until(page, lambda s: s[0] == "paused")
        assert "paused" in page.inner_text("#safety-status")
        assert ther.post(f"/api/sessions/{sid}/resume").status_code == 200
        later = _until(page, lambda s: s[0] == "running" and s[2] > first[2], timeout=40.0)
        assert later[1] != first[1]  # "Repetition 2 of 3" after "Repetition 1 of 3"
        page.click("#safety-estop")
        page.wait_for_selector("#safety-ack[data-kind]", timeout=5_000)
        assert page.inner_text("#safety-ack").startswith(("Stop sent", "Stopped"))
        page.wait_for_selector("#safety-ack[data-kind='done']", timeout=30_000)
        assert _until(page, lambda s: s[0] == "stopped")[0] == "stopped"
        page.wait_for_selector("#ended-text", timeout=15_000)
        assert "you can let go now" in page.inner_text("#ended-text").lower()
        keep("patient_page_stopped.png", page.screenshot(full_page=True))
    finally:
        context.close()
        ther.post(f"/api/sessions/{sid}/stop")
