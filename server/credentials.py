"""Server-chosen secrets for patient log-ins: usernames, first passwords, invitation codes.

The server picks a new patient account's username so that creating one never tells a
therapist whether some username exists (a chosen name that is taken would have to be
refused). Everything comes from ``secrets`` (the OS CSPRNG). The alphabet leaves out
look-alikes (0/o, 1/l/i) so a code can be read aloud or copied from paper.
"""

from __future__ import annotations

import hashlib
import secrets

ALPHABET = "abcdefghjkmnpqrstuvwxyz23456789"  # 31 symbols, no 0 o 1 l i
USERNAME_PREFIX = "pt-"
USERNAME_SYMBOLS = 8  # ~40 bits: collisions are rare and retried, never reported
PASSWORD_GROUPS = 4  # 4 x 4 symbols ~ 79 bits
INVITATION_GROUPS = 3  # 3 x 4 symbols ~ 59 bits; one use, 7 days, log-in required


def _symbols(n: int) -> str:
    return "".join(secrets.choice(ALPHABET) for _ in range(n))


def _grouped(groups: int) -> str:
    return "-".join(_symbols(4) for _ in range(groups))


def patient_username() -> str:
    """A fresh username such as ``pt-k7m2x9qa`` (matches the account-name rule)."""
    return USERNAME_PREFIX + _symbols(USERNAME_SYMBOLS)


def first_password() -> str:
    """A fresh password such as ``k7m2-x9qa-…`` (19 characters)."""
    return _grouped(PASSWORD_GROUPS)


def invitation_code() -> str:
    """A fresh invitation code such as ``K7M2-X9QA-RT4D``."""
    return _grouped(INVITATION_GROUPS).upper()


def invitation_digest(code: str) -> str:
    """SHA-256 of a code in its canonical form (upper case, no dashes or spaces)."""
    canonical = code.replace("-", "").replace(" ", "").upper()
    return hashlib.sha256(canonical.encode()).hexdigest()
