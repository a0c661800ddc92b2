"""The last words of a command: one line on stderr, for a person or for the journal.

On a terminal (or any stderr that is not the journal) a fatal error is the one line
``rtdpd: error: ...`` the CLI always printed. In service mode — ``serve --json-logs``, or
stderr is the journal stream systemd connected (``JOURNAL_STREAM`` names its device:inode) —
it is a JSON line like every other log line, with the syslog priority prefix ``<3>`` (``<2>``
for a bug) when stderr is the journal, so ``journalctl -p warning -u rtdpd`` shows why the
daemon died and ``journalctl -o cat | jq`` reads it. A bug (an exception that is not one of
ours) is one line too, its traceback a JSON field in service mode; ``RTDPD_TRACEBACK=1``
lets it through as Python prints it.
"""

from __future__ import annotations

import logging
import sys
import traceback
from collections.abc import Sequence

from rtdpd.service.logs import _dumps, _priority_prefix, stderr_is_journal

#: Exit status and the words before the message, per kind of fatal error.
KINDS = {
    "usage": (2, "error"),
    "config": (2, "config error"),
    "plan": (1, "cannot plan"),
    "failed": (1, "error"),
    "bug": (1, "internal error"),
}


def service_mode(argv: Sequence[str] | None, json_logs: bool | None = None) -> bool:
    """Whether fatal errors go out as JSON: ``--json-logs`` given (or, unparsed, on the command
    line) or stderr is systemd's journal stream."""
    if json_logs is None:
        args = sys.argv[1:] if argv is None else list(argv)
        json_logs = "--json-logs" in args
    return bool(json_logs) or stderr_is_journal()


def root_cause(exc: BaseException) -> str | None:
    """The innermost ``__cause__`` of ``exc`` as one line (``FileNotFoundError: ...``), or None."""
    seen = [exc]
    while (cause := seen[-1].__cause__) is not None and all(cause is not e for e in seen):
        seen.append(cause)
    if len(seen) == 1:
        return None
    root = seen[-1]
    return " ".join(f"{type(root).__name__}: {root}".split())[:300]


def report(
    kind: str, message: str, *, service: bool, command: str | None = None, exc: BaseException | None = None
) -> int:
    """Write the fatal error of ``kind`` (see :data:`KINDS`) to stderr; return the exit status."""
    status, words = KINDS[kind]
    text = " ".join(str(message).splitlines())  # one line, whatever the message held
    if not service:
        hint = " (a bug in rtdpd: please report it; RTDPD_TRACEBACK=1 shows where)" if kind == "bug" else ""
        print(f"rtdpd: {words}: {text}{hint}", file=sys.stderr, flush=True)
        return status
    fields: dict[str, object] = {"error": text, "kind": kind, "exit_status": status}
    if command:
        fields["command"] = command
    if exc is not None:
        fields["error_class"] = type(exc).__name__
        if kind == "bug":
            fields["traceback"] = "".join(traceback.format_exception(exc))
        elif (cause := root_cause(exc)) is not None:
            fields["cause"] = cause
    import structlog  # service mode only: a terminal's one line needs none of it

    renderer = structlog.processors.JSONRenderer(serializer=_dumps)
    processors = [
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        _priority_prefix(renderer) if stderr_is_journal() else renderer,
    ]
    logger = structlog.wrap_logger(
        structlog.PrintLogger(file=sys.stderr),
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(logging.DEBUG),
    )
    method = logger.critical if kind == "bug" else logger.error
    method("rtdpd.failed", **fields)
    sys.stderr.flush()
    return status
