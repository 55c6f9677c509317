"""Errors raised by control/: each message names the field and what would have worked."""

from __future__ import annotations


class ControlError(Exception):
    """Base class for control-layer errors."""


class ConfigError(ControlError, ValueError):
    """A parameter is outside its valid range or has the wrong shape."""


class ModelError(ControlError):
    """The MuJoCo model is missing an element or does not compile."""


class UnstableSimulation(ControlError):
    """The simulation produced a non-finite state or left the safe envelope."""


def require(condition: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(message)


def require_range(name: str, value: float, low: float, high: float, unit: str = "") -> None:
    """Check ``low <= value <= high`` (and finiteness); the error names the field and range."""
    import math

    suffix = f" {unit}" if unit else ""
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigError(f"{name} = {value!r}{suffix} is outside [{low}, {high}]{suffix}")
