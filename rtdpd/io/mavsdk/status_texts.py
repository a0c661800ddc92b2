"""STATUSTEXT to the ground station through MAVSDK's ServerUtility, never blocking the caller."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from rtdpd import clock

#: Our log levels as MAVSDK's StatusTextType names (MAVSDK sends MAV_SEVERITY_ERROR 3, WARNING 4, INFO 6).
_TEXT_TYPES = {"critical": "CRITICAL", "error": "ERROR", "warning": "WARNING", "info": "INFO", "debug": "DEBUG"}


class StatusTexts:
    """STATUSTEXT to the ground station without ever blocking the caller.

    :meth:`post` (any thread) queues at most :attr:`QUEUE` texts and at most :attr:`BURST` at once,
    then one per second (a token bucket: a failing mission must not flood a 57600-baud radio); a
    text posted while ``alive()`` is false is dropped, since a text queued in an outage would
    arrive stale. One thread of its own hands them to MAVSDK's ServerUtility plugin.
    """

    QUEUE = 8
    BURST = 5.0
    PER_S = 1.0

    def __init__(self, system: Any, alive: Callable[[], bool]) -> None:
        from mavsdk.plugins.server_utility import ServerUtility

        self._plugin: Any = ServerUtility(system)
        self._alive = alive
        self._cond = threading.Condition()
        self._queue: deque[tuple[str, str]] = deque(maxlen=self.QUEUE)
        self._tokens = self.BURST
        self._t_s = clock.now()
        self._closed = False
        self.sent: list[tuple[str, str]] = []  # (level, text), appended by the sender thread
        self.dropped = 0
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name="rtdpd-statustext", daemon=True)
        self._thread.start()

    def post(self, text: str, level: str = "info") -> bool:
        """Queue ``text`` (cut to MAVLink's 50 bytes); False if it was dropped."""
        now = clock.now()
        with self._cond:
            self._tokens = min(self.BURST, self._tokens + (now - self._t_s) * self.PER_S)
            self._t_s = now
            if self._closed or self._tokens < 1.0 or not self._alive():
                self.dropped += 1
                return False
            self._tokens -= 1.0
            self._queue.append((level, text.encode("utf-8")[:50].decode("utf-8", "ignore")))
            self._cond.notify()
        return True

    def _run(self) -> None:
        from mavsdk.plugins.server_utility import StatusTextType

        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                level, text = self._queue.popleft()
            try:
                self._plugin.send_status_text(StatusTextType[_TEXT_TYPES.get(level, "INFO")], text)
                self.sent.append((level, text))
            except Exception:  # a link error: the text is lost, the flight is not affected
                self.errors += 1

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(1.0)
