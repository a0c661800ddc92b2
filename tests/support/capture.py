"""The daemon's (and its parts') ``log(event, level, **fields)`` calls, kept for assertions."""

from __future__ import annotations

import asyncio
import json
import sys
from collections.abc import Callable
from typing import Any

from rtdpd import clock

LEVELS = ["debug", "info", "warning", "error", "critical"]


class EventLog:
    """Every ``log(event, level, **fields)`` call, in order, with the monotonic time it came.

    ``tracebacks`` counts unhandled exceptions (asyncio's handler, see ``loop_handler``) and error
    events that carry one. With ``echo`` warnings and errors go to stderr for a failing test's
    report. ``wait`` awaits an event (from any thread) instead of polling for it."""

    def __init__(self, echo: bool = True) -> None:
        self.events: list[tuple[float, str, str, dict[str, Any]]] = []
        self.unhandled: list[str] = []
        self.echo = echo
        self._waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = []

    def __call__(self, event: str, level: str = "info", **fields: Any) -> None:
        self.events.append((clock.now(), event, level, fields))
        if self.echo and level in ("warning", "error", "critical"):
            print(f"[{level}] {event} {fields}", file=sys.stderr)
        for loop, changed in list(self._waiters):
            loop.call_soon_threadsafe(changed.set)

    @property
    def entries(self) -> list[tuple[str, str, dict[str, Any]]]:
        """The calls as ``(event, level, fields)``, without their times."""
        return [(e, lv, f) for _, e, lv, f in self.events]

    def named(self, event: str) -> list[dict[str, Any]]:
        return [f for _, e, _, f in self.events if e == event]

    def at_least(self, level: str) -> list[tuple[str, dict[str, Any]]]:
        return [
            (e, f) for _, e, lv, f in self.events if LEVELS.index(lv if lv in LEVELS else "info") >= LEVELS.index(level)
        ]

    @property
    def tracebacks(self) -> int:
        return len(self.unhandled) + sum("Traceback" in json.dumps(f, default=str) for _, _, _, f in self.events)

    def loop_handler(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        self.unhandled.append(str(context.get("message")) + " " + repr(context.get("exception")))

    async def wait(
        self, event: str, pred: Callable[[dict[str, Any]], bool] = lambda f: True, timeout_s: float = 20.0
    ) -> dict[str, Any]:
        """The fields of the first ``event`` (past or coming) that ``pred`` accepts; fail after ``timeout_s``."""
        changed = asyncio.Event()
        waiter = (asyncio.get_running_loop(), changed)
        self._waiters.append(waiter)

        async def first() -> dict[str, Any]:
            seen = 0
            while True:
                changed.clear()  # before reading: a call after this sets it again
                new = self.events[seen:]
                seen += len(new)
                for _, e, _, f in new:
                    if e == event and pred(f):
                        return f
                await changed.wait()

        try:
            return await asyncio.wait_for(first(), timeout_s)
        except TimeoutError:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for the event {event}") from None
        finally:
            self._waiters.remove(waiter)
