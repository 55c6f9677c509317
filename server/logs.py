"""Structured logs: one JSON object per line on stderr (stdlib ``logging``).

Pass structured fields with ``logger.info("msg", extra={"fields": {...}})``; they are merged
into the JSON object. uvicorn's own loggers are routed through the same handler.
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime
from typing import Literal

LOGGER_NAMES = ("telerehab", "uvicorn", "uvicorn.error", "uvicorn.access", "alembic")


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
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure_logging(
    level: str = "INFO", log_format: Literal["json", "text"] = "json"
) -> logging.Handler:
    """Install one stderr handler on the service's loggers; idempotent."""
    handler = logging.StreamHandler(sys.stderr)
    if log_format == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s %(message)s"))
    handler.set_name("telerehab")
    for name in LOGGER_NAMES:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if h.get_name() == "telerehab"]:
            logger.removeHandler(old)
        if name in ("telerehab", "uvicorn", "alembic"):
            logger.addHandler(handler)
            logger.propagate = False
        logger.setLevel(level)
    return handler


def get_logger(name: str) -> logging.Logger:
    """A child of the ``telerehab`` logger."""
    return logging.getLogger(f"telerehab.{name}")
