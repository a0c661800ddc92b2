"""One daemon per control socket: ``<socket>.lock`` beside it, flock'ed and holding the pid.

``rtdpd serve`` takes the lock before it connects to the autopilot, so a second daemon never
touches the vehicle or takes the socket away from a live one; the lock file is never unlinked
(removing it would let two daemons lock two different files).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
from pathlib import Path

from rtdpd.errors import ControlError, DaemonConflict


class SocketLock:
    """The lock file of the control socket at ``socket_path``."""

    def __init__(self, socket_path: Path) -> None:
        self.socket_path = socket_path
        self.path = socket_path.with_name(socket_path.name + ".lock")
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock (or raise :class:`DaemonConflict` naming the pid that holds it)."""
        if self._fd is not None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise ControlError(
                f"cannot create the lock file {self.path}: {exc.strerror or exc} (service.socket_path)"
            ) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise DaemonConflict(
                    f"another rtdpd serve (pid {pid}) owns {self.socket_path}; stop it first (systemctl stop rtdpd)"
                ) from exc
            raise ControlError(f"cannot lock {self.path}: {exc.strerror or exc}") from exc
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            os.close(fd)  # releases the flock

    def check_nobody_listens(self) -> None:
        """Something answering on the path without our lock (an older daemon): leave it alone."""
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            probe.setblocking(False)
            try:
                probe.connect(str(self.socket_path))
            except (FileNotFoundError, ConnectionRefusedError, NotADirectoryError):
                return  # nothing there, or a stale socket file from a daemon that died
            except BlockingIOError:
                pass  # alive, its backlog full
            except OSError:
                return
        raise DaemonConflict(
            f"a process that holds no {self.path.name} already listens on {self.socket_path}; "
            "stop it first (systemctl stop rtdpd)"
        )
