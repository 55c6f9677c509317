"""The therapy-session state machine, as one table of allowed transitions.

::

    created --start--> running --pause--> paused --resume--> running
    running|paused --complete--> completed  (runner: last episode of the last iteration stored;
                                             from paused when it finished before the pause)
    running|paused --fault--> faulted       (runner: worker died, safety limit, ...)
    running|paused --interrupt--> interrupted   (server restarted under a live session)
    interrupted --resume--> running         (continues from the last completed iteration)
    created|running|paused|interrupted --stop|estop--> stopped

User actions are ``start, pause, resume, stop, estop``; ``complete, fault, interrupt`` are
reported by the runner / start-up code. ``completed``, ``stopped`` and ``faulted`` are final.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    STOPPED = "stopped"
    FAULTED = "faulted"
    INTERRUPTED = "interrupted"


class Transition(StrEnum):
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "estop"
    COMPLETE = "complete"
    FAULT = "fault"
    INTERRUPT = "interrupt"


USER_ACTIONS: tuple[Transition, ...] = (
    Transition.START,
    Transition.PAUSE,
    Transition.RESUME,
    Transition.STOP,
    Transition.ESTOP,
)
FINAL: frozenset[Status] = frozenset({Status.COMPLETED, Status.STOPPED, Status.FAULTED})
LIVE: frozenset[Status] = frozenset({Status.RUNNING, Status.PAUSED})

_S, _T = Status, Transition
TRANSITIONS: dict[tuple[Status, Transition], Status] = {
    (_S.CREATED, _T.START): _S.RUNNING,
    (_S.CREATED, _T.STOP): _S.STOPPED,
    (_S.CREATED, _T.ESTOP): _S.STOPPED,
    (_S.RUNNING, _T.PAUSE): _S.PAUSED,
    (_S.RUNNING, _T.STOP): _S.STOPPED,
    (_S.RUNNING, _T.ESTOP): _S.STOPPED,
    (_S.RUNNING, _T.COMPLETE): _S.COMPLETED,
    (_S.RUNNING, _T.FAULT): _S.FAULTED,
    (_S.RUNNING, _T.INTERRUPT): _S.INTERRUPTED,
    (_S.PAUSED, _T.RESUME): _S.RUNNING,
    (_S.PAUSED, _T.STOP): _S.STOPPED,
    (_S.PAUSED, _T.ESTOP): _S.STOPPED,
    (_S.PAUSED, _T.COMPLETE): _S.COMPLETED,
    (_S.PAUSED, _T.FAULT): _S.FAULTED,
    (_S.PAUSED, _T.INTERRUPT): _S.INTERRUPTED,
    (_S.INTERRUPTED, _T.RESUME): _S.RUNNING,
    (_S.INTERRUPTED, _T.STOP): _S.STOPPED,
    (_S.INTERRUPTED, _T.ESTOP): _S.STOPPED,
    (_S.INTERRUPTED, _T.FAULT): _S.FAULTED,
}


class IllegalTransitionError(Exception):
    """A transition that the table does not allow; ``allowed`` lists the user actions that are."""

    def __init__(self, status: Status, attempted: str) -> None:
        self.status = status
        self.allowed = allowed_actions(status)
        options = ", ".join(self.allowed) if self.allowed else "none (the session has ended)"
        super().__init__(
            f"cannot {attempted} a session that is {status.value}; allowed actions: {options}"
        )


def next_status(status: Status | str, transition: Transition | str) -> Status:
    """The status after ``transition``; raises ``IllegalTransitionError`` if not allowed."""
    current, move = Status(status), Transition(transition)
    try:
        return TRANSITIONS[(current, move)]
    except KeyError:
        raise IllegalTransitionError(current, move.value) from None


def is_allowed(status: Status | str, transition: Transition | str) -> bool:
    """True when ``transition`` may be applied in ``status``."""
    return (Status(status), Transition(transition)) in TRANSITIONS


def allowed_actions(status: Status | str) -> tuple[Transition, ...]:
    """The user actions allowed from ``status``, in the order of ``USER_ACTIONS``."""
    current = Status(status)
    return tuple(a for a in USER_ACTIONS if (current, a) in TRANSITIONS)


def transition_to(status: Status | str, target: Status | str) -> Transition:
    """The transition that leads from ``status`` to ``target`` (prefers non-e-stop)."""
    current, goal = Status(status), Status(target)
    for (source, move), result in TRANSITIONS.items():
        if source == current and result == goal:
            return move
    raise IllegalTransitionError(current, f"mark {goal.value}")
