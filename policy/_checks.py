"""Validation helpers for the configuration dataclasses.

Each helper raises :class:`PolicyError` naming the field, the value found and the valid range.
"""

from __future__ import annotations

from collections.abc import Iterable

from policy.errors import PolicyError


def positive(owner: str, name: str, value: float) -> None:
    """Require ``value > 0``."""
    if not value > 0.0:
        raise PolicyError(f"{owner}.{name} must be > 0, got {value!r}")


def non_negative(owner: str, name: str, value: float) -> None:
    """Require ``value >= 0``."""
    if not value >= 0.0:
        raise PolicyError(f"{owner}.{name} must be >= 0, got {value!r}")


def optional_positive(owner: str, name: str, value: float | None) -> None:
    """Require ``value`` to be ``None`` (disabled) or ``> 0``."""
    if value is not None and not value > 0.0:
        raise PolicyError(f"{owner}.{name} must be None (off) or > 0, got {value!r}")


def in_range(owner: str, name: str, value: float, low: float, high: float) -> None:
    """Require ``low <= value <= high``."""
    if not low <= value <= high:
        raise PolicyError(f"{owner}.{name} must be in [{low}, {high}], got {value!r}")


def int_at_least(owner: str, name: str, value: int, low: int) -> None:
    """Require an integer ``value >= low``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise PolicyError(f"{owner}.{name} must be an integer >= {low}, got {value!r}")


def choice(owner: str, name: str, value: str, options: Iterable[str]) -> None:
    """Require ``value`` to be one of ``options``."""
    allowed = tuple(options)
    if value not in allowed:
        raise PolicyError(f"{owner}.{name} is {value!r}; valid: {', '.join(allowed)}")
