"""Shared memory between the web process and a control worker (no pickling per sample).

One ``multiprocessing.RawArray`` of float64 per worker, created by the web process and handed
to the worker at spawn, holds one block per slot (a session the worker steps); each block:

* state block (the worker writes it every 20 steps, 50 Hz; seqlock: the sequence number is
  odd while writing), latest value wins, read by the live WebSocket and the 3D views;
* command flags (web writes): pause, stop, estop;
* two human-input buffers (web writes): [fx, fy, fz, stamp, seen] per side, ``stamp`` a
  ``time.monotonic()`` value, ``seen`` the worker sample time [s] of the frame the human was
  looking at (NaN: unknown); the worker applies them through
  :class:`control.humans.ExternalInput` (TTL and clamp enforced in the worker; ``seen``
  becomes the record's ``therapist_input_age``).
"""

from __future__ import annotations

import time
from multiprocessing.sharedctypes import RawArray
from typing import Any

import numpy as np

from control.state import LiveFrame
from control.types import FloatArray

PHASES = ("idle", "approach", "episode", "update", "paused")
# state layout (float64 slots)
_FIELDS = {
    "seq": 1,
    "time": 1,
    "iteration": 1,
    "episode": 1,
    "phase": 1,
    "x_e": 2,
    "x_r": 2,
    "patient": 3,
    "therapist": 3,
    "corrective_force": 2,
    "patient_force": 2,
    "therapist_force": 2,
    "f_ext_therapist": 2,
    "overruns": 1,
    "wall_time": 1,
}
_OFFSETS: dict[str, slice] = {}
_pos = 0
for _name, _size in _FIELDS.items():
    _OFFSETS[_name] = slice(_pos, _pos + _size)
    _pos += _size
STATE_SIZE = _pos
FLAGS = {"pause": 0, "stop": 1, "estop": 2}
N_FLAGS = 4
INPUT_SIZE = 5  # fx, fy, fz [N], stamp [s], seen [s]


def block_size(n_bodies: int) -> int:
    """Float64 slots of one block (state, body poses, flags, two input buffers)."""
    return STATE_SIZE + 7 * n_bodies + N_FLAGS + 2 * INPUT_SIZE


class SharedBlock:
    """Views onto one block of a shared array: state (+ body poses), flags and two input
    buffers; block ``index`` of ``raw`` (a new array of one block when ``raw`` is None)."""

    def __init__(self, n_bodies: int, raw: Any | None = None, index: int = 0) -> None:
        self.n_bodies, self.index = n_bodies, index
        size = block_size(n_bodies)
        self.raw = raw if raw is not None else RawArray("d", size)
        whole = np.frombuffer(self.raw, dtype=np.float64)
        buf = whole[index * size : (index + 1) * size]
        self.state = buf[:STATE_SIZE]
        end_poses = STATE_SIZE + 7 * n_bodies
        self.poses = buf[STATE_SIZE:end_poses].reshape(n_bodies, 7)
        self.flags = buf[end_poses : end_poses + N_FLAGS]
        start = end_poses + N_FLAGS
        self.patient_input = buf[start : start + INPUT_SIZE]
        self.therapist_input = buf[start + INPUT_SIZE : start + 2 * INPUT_SIZE]
        if raw is None:
            self.patient_input[3] = self.therapist_input[3] = -np.inf
            self.patient_input[4] = self.therapist_input[4] = np.nan

    @classmethod
    def slots(cls, n_bodies: int, count: int) -> list[SharedBlock]:
        """``count`` blocks in one new shared array (one worker's slots)."""
        raw = RawArray("d", count * block_size(n_bodies))
        blocks = [cls(n_bodies, raw, i) for i in range(count)]
        for block in blocks:
            block.reset()
        return blocks

    def reset(self) -> None:
        """Flags down, browser forces expired and zero, no state sample yet (``wall_time``
        0): a slot's next session starts clean. Only while no worker writes the block."""
        self.flags[:] = 0.0
        for buf in (self.patient_input, self.therapist_input):
            buf[3] = -np.inf
            buf[0:3] = 0.0
        state = self.begin_write()
        state[1:] = 0.0
        self.poses[:] = 0.0
        self.end_write()

    def __getstate__(self) -> dict[str, Any]:
        return {"n_bodies": self.n_bodies, "raw": self.raw, "index": self.index}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["n_bodies"], state["raw"], state.get("index", 0))  # type: ignore[misc]

    # -------------------------------------------------------------- flags (web side)
    def set_flag(self, name: str, value: bool = True) -> None:
        """Raise or clear a command flag (pause, stop, estop)."""
        self.flags[FLAGS[name]] = 1.0 if value else 0.0

    def flag(self, name: str) -> bool:
        """Whether a command flag is raised."""
        return bool(self.flags[FLAGS[name]] > 0.5)

    # -------------------------------------------------------------- state (worker side)
    def begin_write(self) -> FloatArray:
        """Start a write: the sequence number becomes odd; returns the state array."""
        self.state[0] += 1.0
        return self.state

    def end_write(self) -> None:
        """Finish a write: the sequence number becomes even again."""
        self.state[0] += 1.0

    def write_phase(self, phase: str, iteration: int, episode: int) -> None:
        """Update phase and progress only (between episodes)."""
        s = self.begin_write()
        s[_OFFSETS["phase"]] = PHASES.index(phase)
        s[_OFFSETS["iteration"]] = iteration
        s[_OFFSETS["episode"]] = episode
        s[_OFFSETS["wall_time"]] = time.monotonic()
        self.end_write()

    # -------------------------------------------------------------- reader (web side)
    def read(self, status: str, retries: int = 50) -> LiveFrame | None:
        """A consistent copy of the latest state, or None if the writer kept it busy."""
        for _ in range(retries):
            before = self.state[0]
            if before % 2 == 0:
                snap, poses = self.state.copy(), self.poses.copy()
                if self.state[0] == before:
                    return _frame(snap, poses, status)
            time.sleep(1e-5)
        return None


def _frame(s: FloatArray, poses: FloatArray, status: str) -> LiveFrame:
    def get(name: str) -> Any:
        return tuple(float(v) for v in s[_OFFSETS[name]])

    return LiveFrame(
        time=float(s[_OFFSETS["time"]][0]),
        iteration=int(s[_OFFSETS["iteration"]][0]),
        episode=int(s[_OFFSETS["episode"]][0]),
        status=status,
        phase=PHASES[int(s[_OFFSETS["phase"]][0])],
        x_e=get("x_e"),
        x_r=get("x_r"),
        patient=get("patient"),
        therapist=get("therapist"),
        corrective_force=get("corrective_force"),
        patient_force=get("patient_force"),
        therapist_force=get("therapist_force"),
        f_ext_therapist=get("f_ext_therapist"),
        body_poses=poses,
        overruns=int(s[_OFFSETS["overruns"]][0]),
        wall_time=float(s[_OFFSETS["wall_time"]][0]),
    )


def offsets() -> dict[str, slice]:
    """Slots of each state field (for the worker's writer)."""
    return dict(_OFFSETS)
