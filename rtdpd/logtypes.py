"""The one shape of a log callable, shared by every layer that reports events.

``log(event, level="warning", **fields)``: structlog's bound logger in service mode, a list's
append in tests (``tests.support.capture.EventLog``), a no-op where nobody listens.
"""

from __future__ import annotations

from collections.abc import Callable

Log = Callable[..., None]
