"""structlog set-up: JSON lines under systemd or when not on a terminal, readable otherwise.

Under systemd (stderr is the journal stream named by ``JOURNAL_STREAM``) every line starts with
the syslog priority prefix ``<N>`` that journald reads (SyslogLevelPrefix=), so
``journalctl -p warning -u rtdpd`` shows warnings and errors and the stored message is the bare
JSON object for ``jq``. MAVSDK's own C++ log is routed into the same logger
(:func:`route_mavsdk_log`), so nothing else reaches stderr.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
from typing import Any

from rtdpd.service.mavsdk_noise import mavsdk_level

_LEVELS = {"debug", "info", "warning", "error", "critical"}
#: syslog priorities of our levels (sd-daemon(3): <7> debug ... <2> critical).
SYSLOG_PRIORITY = {"debug": 7, "info": 6, "warning": 4, "error": 3, "critical": 2}
_NUMERIC = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def stderr_is_journal() -> bool:
    """Whether stderr is the journal stream systemd connected (``JOURNAL_STREAM`` is its device:inode)."""
    stream = os.environ.get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(x) for x in stream.split(":"))
        st = os.fstat(sys.stderr.fileno())
    except (ValueError, OSError, AttributeError):
        return False
    return (st.st_dev, st.st_ino) == (dev, ino)


def _finite(obj: Any) -> Any:
    """NaN and infinities as null: ``json.dumps`` would write ``NaN``, which no JSON reader takes."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _dumps(obj: Any, **kw: Any) -> str:
    return json.dumps(_finite(obj), allow_nan=False, default=str, **{k: v for k, v in kw.items() if k != "default"})


def _priority_prefix(renderer: Any) -> Any:
    def render(logger: Any, method: str, event: dict[str, Any]) -> str:
        level = str(event.get("level", method))
        return f"<{SYSLOG_PRIORITY.get(level, 6)}>{renderer(logger, method, event)}"

    return render


def configure(json_lines: bool | None = None, *, journal: bool | None = None, level: str = "info") -> Any:
    """Configure structlog once and return a bound logger; ``level`` is the least level logged."""
    import structlog  # here, not at import: a CLI error's one line on a terminal needs no structlog

    if journal is None:
        journal = stderr_is_journal()
    if json_lines is None:
        json_lines = journal or bool(os.environ.get("INVOCATION_ID")) or not sys.stderr.isatty()
    renderer: Any = (
        structlog.processors.JSONRenderer(serializer=_dumps)
        if json_lines
        else structlog.dev.ConsoleRenderer(colors=False)
    )
    if journal:
        renderer = _priority_prefix(renderer)
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(_NUMERIC.get(level, logging.INFO)),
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


def route_mavsdk_log(log: Any, level: str = "warning") -> None:
    """MAVSDK's C++ log into ``log`` as ``mavsdk`` events from ``level`` up, instead of its own
    coloured lines on stderr. MAVSDK calls back from its threads; the logger only writes a line."""
    from mavsdk import LogLevel, log_subscribe

    names = {LogLevel.DEBUG: "debug", LogLevel.INFO: "info", LogLevel.WARN: "warning", LogLevel.ERROR: "error"}
    least = _NUMERIC.get(level, logging.WARNING)

    def on_log(lvl: Any, message: str, file: str | None, line: int) -> bool:
        name = mavsdk_level(names.get(lvl, "info"), message)  # the shutdown's own noise: debug
        if _NUMERIC[name] >= least:
            where = f"{file}:{line}" if file else None
            log("mavsdk", level=name, message=message.strip(), source=where)
        return True  # never MAVSDK's own line as well

    log_subscribe(on_log)
