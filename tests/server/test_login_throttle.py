"""Failed log-ins lock a username for a while: guessing a password cannot run at full speed."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from server.throttle import LoginThrottle
from tests.server.server_testkit import PASSWORD, LiveServer, make_settings, run_server

LOCKOUT = 1.5  # [s], short so the test can wait it out


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_the_fifth_failure_in_the_window_locks_the_username() -> None:
    clock = FakeClock()
    throttle = LoginThrottle(max_failures=5, window=300.0, lockout=60.0, clock=clock)
    assert [throttle.failed("Alice") for _ in range(5)] == [False] * 4 + [True]
    assert throttle.retry_after("alice") == 60  # usernames are case-folded
    assert throttle.retry_after("bob") == 0
    clock.now += 59.2
    assert throttle.retry_after("alice") == 1
    clock.now += 1.0
    assert throttle.retry_after("alice") == 0


def test_failures_older_than_the_window_do_not_count() -> None:
    clock = FakeClock()
    throttle = LoginThrottle(max_failures=3, window=10.0, lockout=5.0, clock=clock)
    throttle.failed("alice")
    throttle.failed("alice")
    clock.now += 10.5
    assert throttle.failed("alice") is False
    assert throttle.retry_after("alice") == 0


def test_a_correct_log_in_clears_the_failure_history() -> None:
    throttle = LoginThrottle(max_failures=2, window=60.0, lockout=60.0, clock=FakeClock())
    throttle.failed("alice")
    throttle.succeeded("alice")
    assert throttle.failed("alice") is False


def test_nonsense_limits_are_refused_with_the_field_named() -> None:
    with pytest.raises(ValueError, match="max_failures must be >= 1"):
        LoginThrottle(max_failures=0)
    with pytest.raises(ValueError, match="window and lockout must be > 0"):
        LoginThrottle(lockout=0.0)


@pytest.fixture
def throttled(database_url: str, tmp_path: Path) -> Iterator[LiveServer]:
    settings = make_settings(tmp_path, database_url, login_max_failures=3, login_lockout=LOCKOUT)
    with run_server(settings) as handle:
        handle.add_user("therapist-a", "therapist")
        handle.add_user("therapist-b", "therapist")
        handle.add_user("admin", "admin")
        yield handle


def _token(live: LiveServer, username: str, password: str) -> tuple[int, dict[str, str], str]:
    response = live.client().post(
        "/api/auth/token", data={"username": username, "password": password}
    )
    return response.status_code, dict(response.headers), response.text


def test_a_locked_username_is_refused_even_with_the_right_password(
    throttled: LiveServer,
) -> None:
    codes = [_token(throttled, "therapist-a", "guess")[0] for _ in range(3)]
    assert codes == [401, 401, 401]
    code, headers, text = _token(throttled, "therapist-a", PASSWORD)
    assert code == 429
    assert 1 <= int(headers["retry-after"]) <= 2
    assert "try again in" in text
    cookie = throttled.client().post(
        "/api/auth/login", data={"username": "therapist-a", "password": PASSWORD}
    )
    assert cookie.status_code == 429  # the cookie log-in shares the lock
    assert _token(throttled, "therapist-b", PASSWORD)[0] == 200  # others are unaffected


def test_the_lock_expires_and_is_audited(throttled: LiveServer) -> None:
    import time

    for _ in range(3):
        _token(throttled, "therapist-a", "guess")
    time.sleep(LOCKOUT + 0.2)
    assert _token(throttled, "therapist-a", PASSWORD)[0] == 200
    entries = throttled.as_user("admin").get("/api/audit", params={"limit": 50}).json()["items"]
    locked = [e for e in entries if e["action"] == "auth.login_locked"]
    assert len(locked) == 1
    assert locked[0]["details"] == {"username": "therapist-a", "seconds": LOCKOUT}
