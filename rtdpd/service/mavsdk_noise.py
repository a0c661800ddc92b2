"""MAVSDK log lines that are not news: the level they are journalled at instead of MAVSDK's.

When the daemon stops (a refused start, SIGTERM) it closes MAVSDK's sockets while MAVSDK's
receive thread still waits on them; that thread then logs ``... Bad file descriptor`` at error
level, which reads as a fault in a journal filtered by priority though it is only the shutdown.
Nothing but our own teardown closes MAVSDK's descriptors, so that line is always this.
"""

from __future__ import annotations

#: Substrings of MAVSDK messages that only the daemon's own teardown produces.
TEARDOWN_NOISE = ("Bad file descriptor",)


def mavsdk_level(level: str, message: str) -> str:
    """The level to journal a MAVSDK line at: ``debug`` for teardown noise, else MAVSDK's own."""
    return "debug" if any(s in message for s in TEARDOWN_NOISE) else level
