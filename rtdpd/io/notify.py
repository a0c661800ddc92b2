"""systemd's notify protocol (READY=1, STATUS=..., WATCHDOG=1) without a dependency.

Silent when not started by systemd (no ``NOTIFY_SOCKET``), so the daemon runs the same in a
terminal.
"""

from __future__ import annotations

import contextlib
import os
import socket


class SystemdNotifier:
    def __init__(self, address: str | None = None) -> None:
        addr = os.environ.get("NOTIFY_SOCKET") if address is None else address
        self._addr: str | None = None
        self._sock: socket.socket | None = None
        if addr:
            self._addr = "\0" + addr[1:] if addr.startswith("@") else addr
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        usec = os.environ.get("WATCHDOG_USEC")
        self.watchdog_interval_s = int(usec) / 2e6 if usec and usec.isdigit() else None

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, **fields: str | int) -> None:
        """Send ``KEY=value`` lines, e.g. ``notify(READY=1, STATUS="connected")``."""
        if self._sock is None or self._addr is None:
            return
        msg = "\n".join(f"{k}={v}" for k, v in fields.items()).encode()
        with contextlib.suppress(OSError):  # systemd gone: nothing useful to do
            self._sock.sendto(msg, self._addr)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
