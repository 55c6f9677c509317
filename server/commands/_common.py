"""Helpers shared by the CLI commands: settings from flags + environment, clear errors."""

from __future__ import annotations

import sys
from typing import Any

from pydantic import ValidationError

from server.settings import Settings, load_settings


class CommandError(Exception):
    """A problem the user can fix; printed without a traceback."""


def settings_from(**overrides: Any) -> Settings:
    """Settings from ``TELEREHAB_*`` with command-line overrides; ``CommandError`` if invalid."""
    try:
        return load_settings(**overrides)
    except ValidationError as exc:
        raise CommandError(describe_validation_error(exc, "setting")) from None


def describe_validation_error(exc: ValidationError, what: str) -> str:
    lines = []
    for error in exc.errors():
        where = ".".join(str(p) for p in error["loc"])
        prefix = f"{where}: " if where else ""
        lines.append(f"  {prefix}{error['msg'].removeprefix('Value error, ')}")
    return f"invalid {what}s:\n" + "\n".join(lines)


def fail(message: str) -> int:
    print(f"telerehab: error: {message}", file=sys.stderr)
    return 2
