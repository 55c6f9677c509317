"""The session state machine table (pure; no database)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.sessions.state_machine import (
    FINAL,
    TRANSITIONS,
    USER_ACTIONS,
    IllegalTransitionError,
    Status,
    Transition,
    allowed_actions,
    is_allowed,
    next_status,
    transition_to,
)


def test_happy_path_created_running_paused_running_completed() -> None:
    status = Status.CREATED
    for move, expected in (
        (Transition.START, Status.RUNNING),
        (Transition.PAUSE, Status.PAUSED),
        (Transition.RESUME, Status.RUNNING),
        (Transition.COMPLETE, Status.COMPLETED),
    ):
        status = next_status(status, move)
        assert status == expected


def test_interrupted_session_can_resume_or_stop() -> None:
    assert next_status("interrupted", "resume") == Status.RUNNING
    assert next_status("interrupted", "stop") == Status.STOPPED
    assert allowed_actions("interrupted") == (Transition.RESUME, Transition.STOP, Transition.ESTOP)


@pytest.mark.parametrize("status", sorted(FINAL))
def test_final_statuses_allow_nothing(status: Status) -> None:
    assert allowed_actions(status) == ()
    assert not [key for key in TRANSITIONS if key[0] == status]


@pytest.mark.parametrize("status", [s for s in Status if s not in FINAL])
def test_estop_is_allowed_from_every_live_or_waiting_status(status: Status) -> None:
    assert next_status(status, Transition.ESTOP) == Status.STOPPED


def test_illegal_transition_lists_the_allowed_actions() -> None:
    with pytest.raises(IllegalTransitionError) as caught:
        next_status("created", "pause")
    assert caught.value.allowed == (Transition.START, Transition.STOP, Transition.ESTOP)
    assert "cannot pause a session that is created" in str(caught.value)
    assert "start, stop, estop" in str(caught.value)


def test_illegal_transition_from_a_final_status_says_the_session_ended() -> None:
    with pytest.raises(IllegalTransitionError, match="none \\(the session has ended\\)"):
        next_status("completed", "start")


def test_unknown_names_are_rejected_by_the_enums() -> None:
    with pytest.raises(ValueError, match="'launch' is not a valid Transition"):
        next_status("created", "launch")


def test_transition_to_finds_the_runner_event() -> None:
    assert transition_to("running", "completed") == Transition.COMPLETE
    assert transition_to("paused", "completed") == Transition.COMPLETE  # pause raced the end
    assert transition_to("paused", "faulted") == Transition.FAULT
    with pytest.raises(IllegalTransitionError):
        transition_to("created", "completed")


@given(st.lists(st.sampled_from(list(Transition)), max_size=30))
def test_any_sequence_of_moves_stays_in_the_table(moves: list[Transition]) -> None:
    status = Status.CREATED
    for move in moves:
        if not is_allowed(status, move):
            assert move not in allowed_actions(status)
            with pytest.raises(IllegalTransitionError):
                next_status(status, move)
            continue
        assert status not in FINAL
        if move in USER_ACTIONS:
            assert move in allowed_actions(status)
        status = next_status(status, move)
