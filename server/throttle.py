"""Failed log-in throttling: too many wrong passwords for one username lock it briefly.

The key is the username (case-folded), not the client address: clinics sit behind one NAT
and the dashboard's own tests all come from loopback. While a username is locked every
attempt for it is refused with 429 and a ``Retry-After``, the correct password included,
so guessing cannot continue at full speed. State is per process and in memory; a restart
clears it, which only ever unlocks accounts.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class LoginThrottle:
    """Counts failures per username in a sliding window and locks after ``max_failures``.

    ``window`` and ``lockout`` are in seconds; ``clock`` returns monotonic seconds.
    """

    max_failures: int = 5
    window: float = 300.0
    lockout: float = 60.0
    clock: Callable[[], float] = time.monotonic
    _failures: dict[str, deque[float]] = field(default_factory=dict, init=False, repr=False)
    _locked_until: dict[str, float] = field(default_factory=dict, init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.max_failures < 1:
            raise ValueError(f"max_failures must be >= 1, got {self.max_failures}")
        if not (self.window > 0 and self.lockout > 0):
            raise ValueError(
                f"window and lockout must be > 0 s, got {self.window} and {self.lockout}"
            )

    def retry_after(self, username: str) -> int:
        """Whole seconds until ``username`` may try again; 0 when it is not locked."""
        key = username.casefold()
        with self._lock:
            until = self._locked_until.get(key)
            if until is None:
                return 0
            remaining = until - self.clock()
            if remaining <= 0:
                del self._locked_until[key]
                return 0
            return max(1, math.ceil(remaining))

    def failed(self, username: str) -> bool:
        """Record a failed attempt; True when it reaches ``max_failures`` and starts a lockout."""
        key = username.casefold()
        now = self.clock()
        with self._lock:
            recent = self._failures.setdefault(key, deque())
            recent.append(now)
            while recent and recent[0] <= now - self.window:
                recent.popleft()
            locks = len(recent) >= self.max_failures
            if locks:
                self._locked_until[key] = now + self.lockout
                recent.clear()
            self._forget_idle(now)
        return locks

    def succeeded(self, username: str) -> None:
        """A correct log-in clears the username's failure history."""
        with self._lock:
            self._failures.pop(username.casefold(), None)

    def _forget_idle(self, now: float) -> None:
        """Drop usernames with no failure inside the window (bounded memory under spraying)."""
        if len(self._failures) + len(self._locked_until) < 10_000:
            return
        stale = [k for k, q in self._failures.items() if not q or q[-1] <= now - self.window]
        for key in stale:
            del self._failures[key]
        expired = [k for k, until in self._locked_until.items() if until <= now]
        for key in expired:
            del self._locked_until[key]
