"""structlog set-up: JSON lines under systemd or when not on a terminal, readable otherwise."""

from __future__ import annotations

import logging
import os
import sys
from typing import Any

import structlog

_LEVELS = {"debug", "info", "warning", "error", "critical"}


def configure(json_lines: bool | None = None) -> Any:
    """Configure structlog once and return a bound logger."""
    if json_lines is None:
        json_lines = (
            bool(os.environ.get("JOURNAL_STREAM") or os.environ.get("INVOCATION_ID")) or not sys.stderr.isatty()
        )
    renderer: Any = structlog.processors.JSONRenderer() if json_lines else structlog.dev.ConsoleRenderer(colors=False)
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(logging.INFO),
        logger_factory=structlog.PrintLoggerFactory(file=sys.stderr),
        cache_logger_on_first_use=False,
    )
    return structlog.get_logger("rtdpd")


def event_logger(logger: Any) -> Any:
    """A ``log(event, level="info", **fields)`` callable for the daemon: the level names the
    journal's priority (warning for refusals, holds and link loss; error for failures)."""

    def log(event: str, level: str = "info", **fields: Any) -> None:
        method = level if level in _LEVELS else "info"
        getattr(logger, method)(event, **fields)

    return log
