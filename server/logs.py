"""Structured logs: one JSON object per line on stderr (stdlib ``logging``).

Pass structured fields with ``logger.info("msg", extra={"fields": {...}})``; they are merged
into the JSON object. uvicorn's own loggers are routed through the same handler.

No credential reaches a log: :class:`RedactFilter` (on our handler, and on uvicorn's
``uvicorn.access``/``uvicorn.error`` loggers, so a deployment's own handlers get clean
records too) replaces query parameters such as ``token=`` and ``password=``, bearer
credentials, the session cookie and any bare JWT with ``[redacted]`` in the message, its
arguments and the structured fields; the formatter redacts exception text as a last pass.
uvicorn writes the full request line (query string included) of every HTTP request and
WebSocket handshake, which is where tokens leaked before.
"""

from __future__ import annotations

import json
import logging
import re
import sys
from datetime import UTC, datetime
from typing import Any, Literal

LOGGER_NAMES = ("telerehab", "uvicorn", "uvicorn.error", "uvicorn.access", "alembic")
URL_LOGGERS = ("uvicorn.error", "uvicorn.access")  # log request lines with query strings
REDACTED = "[redacted]"
SECRET_PARAMS = (
    "token",
    "access_token",
    "refresh_token",
    "id_token",
    "password",
    "passwd",
    "secret",
    "api_key",
    "apikey",
    "ticket",
)
_PATTERNS = (
    # ?token=..., &password=... (query strings and form bodies)
    re.compile(r"(?i)([?&;](?:" + "|".join(SECRET_PARAMS) + r")=)[^&;\s\"'#]*"),
    # Authorization: Bearer <credential> / Basic <credential>, any quoting
    re.compile(r"(?i)(\b(?:bearer|basic)\s+)[A-Za-z0-9._~+/=-]+"),
    # the session cookie
    re.compile(r"(telerehab_session=)[^;\s\"',]+"),
    # a bare JWT anywhere (header.payload.signature, base64url)
    re.compile(r"()eyJ[A-Za-z0-9_-]{4,}\.eyJ[A-Za-z0-9_-]{4,}\.[A-Za-z0-9_-]+"),
)


def redact(text: str) -> str:
    """``text`` with every credential it contains replaced by ``[redacted]``."""
    for pattern in _PATTERNS:
        text = pattern.sub(lambda m: m.group(1) + REDACTED, text)
    return text


def _redact_value(value: Any) -> Any:
    if isinstance(value, str):
        return redact(value)
    if isinstance(value, dict):
        return {k: _redact_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_redact_value(v) for v in value)
    return value


class RedactFilter(logging.Filter):
    """Redact credentials in a record's message, arguments and structured fields (in place;
    the arguments keep their shape, so formatters that unpack them still work)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if record.args:
            record.args = _redact_value(record.args)
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            record.fields = _redact_value(fields)
        return True


class _RedactingFormatter(logging.Formatter):
    """A text formatter whose output (exception text included) is redacted."""

    def format(self, record: logging.LogRecord) -> str:
        return redact(super().format(record))


class JsonFormatter(logging.Formatter):
    """Render a record as a single-line JSON object with an ISO-8601 UTC time."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, object] = {
            "time": datetime.fromtimestamp(record.created, UTC)
            .isoformat(timespec="milliseconds")
            .replace("+00:00", "Z"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            entry.update(fields)
        if record.exc_info:
            entry["exception"] = redact(self.formatException(record.exc_info))
        return json.dumps(entry, default=str)


def configure_logging(
    level: str = "INFO", log_format: Literal["json", "text"] = "json"
) -> logging.Handler:
    """Install one stderr handler on the service's loggers; idempotent."""
    handler = logging.StreamHandler(sys.stderr)
    if log_format == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(_RedactingFormatter("%(asctime)s %(levelname)s %(name)s %(message)s"))
    handler.set_name("telerehab")
    handler.addFilter(RedactFilter())
    for name in LOGGER_NAMES:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if h.get_name() == "telerehab"]:
            logger.removeHandler(old)
        if name in ("telerehab", "uvicorn", "alembic"):
            logger.addHandler(handler)
            logger.propagate = False
        if name in URL_LOGGERS and not any(isinstance(f, RedactFilter) for f in logger.filters):
            logger.addFilter(RedactFilter())
        logger.setLevel(level)
    return handler


def get_logger(name: str) -> logging.Logger:
    """A child of the ``telerehab`` logger."""
    return logging.getLogger(f"telerehab.{name}")
