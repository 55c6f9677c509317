"""The GUI panels of the two views (viser's control panel, shared by a view's clients).

Therapist panel: session, method, status and progress; pause / resume / stop / e-stop; the
browser force (spring gain, clear-force, current force); a live force plot (uPlot).
Patient panel: progress in large type, one calm instruction, pause and emergency stop.
Buttons report ``(action, client_id)`` to the view, which decides who pressed them.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from control.state import LiveFrame
from web.forces import DEFAULT_GAIN, GAIN_RANGE

Press = Callable[[str, Any], None]  # (action, viser GuiEvent)
PLOT_SECONDS = 6.0  # [s] window of the force plot
PLOT_EVERY = 3  # publish ticks between plot updates (30 Hz / 3 = 10 Hz)
ENABLED_WHEN = {
    "pause": ("running",),
    "resume": ("paused",),
    "stop": ("running", "paused"),
    "estop": ("running", "paused"),
}
STATUS_WORDS = {
    "running": "running",
    "paused": "paused",
    "completed": "completed",
    "stopped": "stopped",
    "faulted": "faulted (see the dashboard)",
    "interrupted": "interrupted",
}


@dataclass(frozen=True)
class SessionInfo:
    """What the panels say about the session (from the server when the views start)."""

    session_id: int
    method: str
    iterations: int
    episodes: int
    patient_code: str = ""
    browser_patient: bool = False
    browser_therapist: bool = False
    input_ttl: float = 0.25  # [s] the session's browser-input TTL: a drag's liveness bound


def progress_percent(frame: LiveFrame, info: SessionInfo) -> float:
    """Share of episodes done (0-100); 100 once completed."""
    if frame.status == "completed":
        return 100.0
    total = max(1, info.iterations * info.episodes)
    done = frame.iteration * info.episodes + frame.episode
    return float(min(100.0, max(0.0, 100.0 * done / total)))


def progress_text(frame: LiveFrame, info: SessionInfo) -> tuple[str, str]:
    """('Iteration 2 of 5', 'Episode 3 of 5'), 1-based, clipped to the plan."""
    it = min(frame.iteration + 1, info.iterations)
    ep = min(frame.episode + 1, info.episodes)
    return f"Iteration {it} of {info.iterations}", f"Episode {ep} of {info.episodes}"


class TherapistPanel:
    """Status, lifecycle buttons, browser force controls and the force plot."""

    def __init__(self, gui: Any, info: SessionInfo, press: Press) -> None:
        self.info = info
        self._status = ""
        self._tick = 0
        self._samples: deque[tuple[float, ...]] = deque(maxlen=int(PLOT_SECONDS * 30))
        gui.configure_theme(control_width="medium", show_logo=False, show_share_button=False)
        gui.main_panel.dock_right()  # the scene keeps the rest of the canvas (drag targets)
        self.status = gui.add_markdown("Waiting for the first state of the session...")
        self.progress = gui.add_progress_bar(0.0, color="blue")
        self.buttons = self._add_buttons(gui, press)
        with gui.add_folder("Your force (drag the purple ball)"):
            self.force_help = gui.add_markdown(self._force_help())
            self.gain = gui.add_slider(
                "Spring gain [N/m]", GAIN_RANGE[0], GAIN_RANGE[1], 10.0, DEFAULT_GAIN
            )
            self.force_text = gui.add_markdown("Your force: **0.0 N**")
            self.clear = gui.add_button("Clear force (release)", icon="hand-stop")
            self.clear.on_click(lambda event: press("clear", event))
        self.plot = gui.add_uplot(
            data=_plot_data(self._samples),
            series=(
                {"label": "t [s]"},
                {"label": "therapist |F| [N]", "stroke": "#9645c8", "width": 2},
                {"label": "observer |f_ext| [N]", "stroke": "#444444", "width": 1},
                {"label": "robot |F_corr| [N]", "stroke": "#1e5ae6", "width": 1},
                {"label": "patient |F| [N]", "stroke": "#f58c1e", "width": 1},
            ),
            title="Forces (last 6 s)",
            scales={"x": {"time": False}, "y": {"range": [0, 30]}},
            aspect=1.6,
        )

    def _force_help(self) -> str:
        if self.info.browser_therapist:
            return (
                "Press and drag the **purple ball** on the therapist arm: the spring pulls "
                "with *gain x distance* (at most 30 N). Releasing the mouse, leaving the page "
                "or losing the connection releases the force at once."
            )
        return (
            "This session's therapist is **simulated** (or none): dragging is off. Create a "
            "session with *therapist: browser* to push from here."
        )

    def _add_buttons(self, gui: Any, press: Press) -> dict[str, Any]:
        specs = (
            ("pause", "Pause", "yellow", "player-pause"),
            ("resume", "Resume", "green", "player-play"),
            ("stop", "Stop session", "gray", "player-stop"),
            ("estop", "EMERGENCY STOP", "red", "alert-octagon"),
        )
        buttons = {}
        for action, label, color, icon in specs:
            button = gui.add_button(label, color=color, icon=icon, disabled=True)
            button.on_click(lambda event, a=action: press(a, event))
            buttons[action] = button
        return buttons

    def update(self, frame: LiveFrame, my_force: tuple[float, float]) -> None:
        """Refresh text on change, the plot at 10 Hz (call inside ``server.atomic()``)."""
        self._samples.append(_sample(frame, time.monotonic()))
        self._tick += 1
        if self._tick % PLOT_EVERY == 0:
            self.plot.data = _plot_data(self._samples)
            self.force_text.content = f"Your force: **{np.hypot(*my_force):.1f} N**"
        status = self._status_text(frame)
        if status != self._status:
            self._status = status
            self.status.content = status
            self.progress.value = progress_percent(frame, self.info)
            for action, button in self.buttons.items():
                button.disabled = frame.status not in ENABLED_WHEN[action]

    def _status_text(self, frame: LiveFrame) -> str:
        it, ep = progress_text(frame, self.info)
        code = f" · patient **{self.info.patient_code}**" if self.info.patient_code else ""
        word = STATUS_WORDS.get(frame.status, frame.status)
        return (
            f"**Session {self.info.session_id}**{code} · method **{self.info.method}**\n\n"
            f"Status: **{word}** · phase {frame.phase}\n\n{it} · {ep}"
        )


class PatientPanel:
    """Large, calm progress and two safety buttons."""

    def __init__(self, gui: Any, info: SessionInfo, press: Press) -> None:
        self.info = info
        self._text = ""
        gui.configure_theme(control_width="large", show_logo=False, show_share_button=False)
        gui.main_panel.dock_right()
        self.headline = gui.add_markdown("## Getting ready...")
        self.progress = gui.add_progress_bar(0.0, color="teal")
        self.hint = gui.add_markdown(self._hint())
        self.pause = gui.add_button("Pause", color="yellow", icon="player-pause", disabled=True)
        self.pause.on_click(lambda event: press("pause", event))
        self.estop = gui.add_button("Stop now", color="red", icon="alert-octagon", disabled=True)
        self.estop.on_click(lambda event: press("estop", event))

    def _hint(self) -> str:
        push = (
            " Hold the **orange ball** and drag it to move your arm."
            if self.info.browser_patient
            else ""
        )
        return f"Follow the **blue ball** with your hand.{push} The orange ball is you."

    def update(self, frame: LiveFrame) -> None:
        """Refresh the headline when the progress or status changes."""
        text = self._headline(frame)
        if text == self._text:
            return
        self._text = text
        self.headline.content = text
        self.progress.value = progress_percent(frame, self.info)
        self.pause.disabled = frame.status != "running"
        self.estop.disabled = frame.status not in ("running", "paused")

    def _headline(self, frame: LiveFrame) -> str:
        it, ep = progress_text(frame, self.info)
        if frame.status == "completed":
            return "## Session complete\n\n### Well done - you can let go now."
        if frame.status == "paused":
            return f"## Paused\n\n### {it} · {ep}\n\nRest a moment; your therapist resumes."
        if frame.status in ("stopped", "faulted", "interrupted"):
            return "## Session ended\n\n### You can let go now."
        return f"## {it}\n\n### {ep}"


def _sample(frame: LiveFrame, now: float) -> tuple[float, ...]:
    return (
        now,
        float(np.hypot(*frame.therapist_force)),
        float(np.hypot(*frame.f_ext_therapist)),
        float(np.hypot(*frame.corrective_force)),
        float(np.hypot(*frame.patient_force)),
    )


def _plot_data(samples: deque[tuple[float, ...]]) -> tuple[np.ndarray, ...]:
    if len(samples) < 2:
        return tuple(np.zeros(2) for _ in range(5))
    arr = np.asarray(samples, dtype=np.float64)
    arr[:, 0] -= arr[-1, 0]  # seconds before now
    return tuple(np.ascontiguousarray(arr[:, k]) for k in range(5))
