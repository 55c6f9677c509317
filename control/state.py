"""Live state of a running session as plain data (no mujoco): what the views and the live
WebSocket show. Positions of the task (x_e, x_r, handles, paths) are in the *patient base
frame* [m] unless the name says world; forces [N]; times [s].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from control.types import FloatArray


@dataclass(frozen=True)
class LiveFrame:
    """The latest state of one session (copied out of the worker, latest value wins)."""

    time: float  # episode time [s]
    iteration: int
    episode: int
    status: str  # created | running | paused | completed | stopped | faulted | interrupted
    phase: str  # idle | approach | episode | update
    x_e: tuple[float, float]  # desired point now
    x_r: tuple[float, float]  # reference point now
    patient: tuple[float, float, float]  # patient handle (patient base frame)
    therapist: tuple[float, float, float]  # therapist handle (therapist base frame)
    corrective_force: tuple[float, float]  # patient-side robot force
    patient_force: tuple[float, float]  # the patient's own force (simulated or browser)
    therapist_force: tuple[float, float]  # the therapist's force on the therapist handle
    f_ext_therapist: tuple[float, float]  # observer estimate on the therapist arm
    body_poses: FloatArray = field(default_factory=lambda: np.zeros((0, 7)))  # (B, 7) world
    overruns: int = 0
    wall_time: float = 0.0  # time.monotonic() when the worker took the sample [s]

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (no body poses: they are for the 3D views)."""
        return {
            "time": self.time,
            "iteration": self.iteration,
            "episode": self.episode,
            "status": self.status,
            "phase": self.phase,
            "x_e": list(self.x_e),
            "x_r": list(self.x_r),
            "patient": list(self.patient),
            "therapist": list(self.therapist),
            "corrective_force": list(self.corrective_force),
            "patient_force": list(self.patient_force),
            "therapist_force": list(self.therapist_force),
            "f_ext_therapist": list(self.f_ext_therapist),
            "overruns": self.overruns,
            "sample_time": self.wall_time,
        }


@dataclass(frozen=True)
class CorrectionNote:
    """One therapist push of the last block and what became of it (for the views).

    ``share`` is the fraction of the correction the next reference kept (0 if unused) and
    ``dropped`` why it was not used at all: "edge" (too close to the start or end of the
    repetition), "older" (not among the repetitions the update uses), "rejected" (the new
    reference failed its safety check), or None.
    """

    episode: int
    time: float  # onset in the repetition [s]
    force: float  # peak of the push [N]
    share: float  # [0, 1]
    shift: float  # how far it moved the reference [m]
    dropped: str | None = None


@dataclass(frozen=True)
class IterationOverlay:
    """What the views draw for the current iteration (patient base frame, planar [m]).

    desired (N, 2): x_e; reference (N, 2): x_r^i in use; gmr_mean (N, 2) and gmr_sd (N, 2):
    the preference model of the *previous* iteration (empty before the first update);
    via_points (L, 2); previous_paths: the last J actual paths, each
    (M, 2). corrections: the last block's therapist pushes; rejected: why its new reference
    was not used (None when it was); limited_by and limit: the bound that made the governor
    scale the corrections (e.g. "max_speed", 0.6 m/s), None and NaN when nothing did.
    """

    iteration: int
    desired: FloatArray
    reference: FloatArray
    gmr_mean: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    gmr_sd: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    via_points: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    previous_paths: tuple[FloatArray, ...] = ()
    corrections: tuple[CorrectionNote, ...] = ()
    rejected: str | None = None
    limited_by: str | None = None
    limit: float = float("nan")


#: Link states, best first: answering quickly; answering late or losing heartbeats; not
#: answering for longer than the lost bound (or dropped); never answered yet.
LINK_STATES = ("good", "degraded", "lost", "unknown")


@dataclass(frozen=True)
class LinkStatus:
    """One connection of a live session, as the link supervisor judges it (for the panels
    and the dashboard): who, over which channel, the state and its numbers."""

    role: str  # therapist | patient
    channel: str  # dashboard (the live WebSocket) | therapist view | patient view
    state: str  # one of LINK_STATES
    rtt: float = float("nan")  # median heartbeat round trip [s]
    loss: float = 0.0  # share of recent heartbeats unanswered in time [-]
    username: str = ""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready (``rtt_ms`` in milliseconds, None when unknown)."""
        rtt = None if self.rtt != self.rtt else round(1000.0 * self.rtt, 1)
        return {
            "role": self.role,
            "channel": self.channel,
            "state": self.state,
            "rtt_ms": rtt,
            "loss": round(self.loss, 4),
            "username": self.username,
        }
