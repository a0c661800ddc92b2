"""The control socket's server: a Unix socket (mode 0660) that stays usable for the pilot.

* at most ``service.max_connections`` connections (never more than the fd limit allows, minus a
  reserve for the daemon's own files); a new connection beyond that closes the one that has been
  idle longest, so a flood of idle connections cannot lock the pilot out;
* an unexpected exception, an eviction, a full table are logged at their 1st, 2nd, 4th, 8th...
  occurrence, so a flood shows in the journal without filling the disk;
* a lock file beside the socket (:mod:`rtdpd.service.control.lock`) keeps a second
  ``rtdpd serve`` from taking the socket away from a live daemon; a socket file is only removed
  by the daemon that made it (same device and inode).

What each connection does is :mod:`rtdpd.service.control.connection`; the commands are
:mod:`rtdpd.service.control.commands`.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import errno
import os
import resource
import socket
import stat
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rtdpd.errors import ControlError
from rtdpd.logtypes import Log
from rtdpd.service.control.commands import Hook, default_log
from rtdpd.service.control.connection import Connection
from rtdpd.service.control.lock import SocketLock

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

FD_RESERVE = 64  # the daemon's own files, MAVSDK, serial ports
ACCEPT_SLACK = 16  # sockets beyond the cap, accepted only to evict an idle one (or to refuse them)
LISTEN_BACKLOG = 1024  # the kernel's queue (costs no fd): a pilot's connect waits in it, not refused
ACCEPT_RETRY_S = 1.0  # after accept() itself failed (EMFILE from elsewhere in the daemon)


class _Throttle:
    """Logs an event kind at its 1st, 2nd, 4th, 8th… occurrence: a flood shows, the disk stays empty."""

    def __init__(self, log: Log) -> None:
        self._log = log
        self._counts: collections.Counter[tuple[str, str]] = collections.Counter()

    def __call__(self, event: str, **fields: Any) -> None:
        key = (event, str(fields.get("where", fields.get("cmd", fields.get("errno", "")))))
        self._counts[key] += 1
        n = self._counts[key]
        if n & (n - 1) == 0:
            if n > 1:
                fields.pop("traceback", None)
            self._log(event, count=n, **fields)


class ControlServer:
    """The control socket of one daemon; see the module docstring for what it protects against."""

    def __init__(self, daemon: Daemon, path: str | Path | None = None, *, log: Log | None = None) -> None:
        self.daemon = daemon
        self.path = Path(path if path is not None else daemon.cfg.service.socket_path)
        self._lock = SocketLock(self.path)
        self.lock_path = self._lock.path
        self.log = _Throttle(log or default_log)
        self.idle_timeout_s = float(daemon.cfg.service.idle_timeout_s)
        self.max_connections = int(daemon.cfg.service.max_connections)
        self.connection_cap = self.max_connections  # lowered to what the fd limit allows in start()
        self.before_execute: Hook | None = None  # tests pause a request here
        self.stats: collections.Counter[str] = collections.Counter()
        self._listener: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._accepting = False
        self._retry: asyncio.TimerHandle | None = None
        self._pending = 0  # accepted, transport not made yet
        self._open: set[Connection] = set()  # every fd of ours, until connection_lost (closing ones too)
        self._connecting: set[asyncio.Task[None]] = set()
        self._socket_id: tuple[int, int] | None = None
        self._conns: dict[Connection, None] = {}
        self._idle_order: collections.OrderedDict[Connection, None] = collections.OrderedDict()

    # the lock ---------------------------------------------------------------------

    def acquire(self) -> None:
        """Take ``<socket>.lock`` (or raise :class:`DaemonConflict`); ``serve`` calls this before
        connecting to the autopilot, so a second daemon never touches the vehicle or the socket."""
        self._lock.acquire()

    # lifecycle --------------------------------------------------------------------

    async def start(self) -> None:
        self.acquire()
        try:
            self._lock.check_nobody_listens()
            self.connection_cap = _connection_cap(self.max_connections)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()  # ours to replace: we hold the lock and nobody answers on it
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                sock.bind(str(self.path))
                os.chmod(self.path, 0o660)
                st = os.stat(self.path)
                self._socket_id = (st.st_dev, st.st_ino)
                sock.listen(LISTEN_BACKLOG)
                sock.setblocking(False)
            except BaseException:
                sock.close()
                raise
            self._listener = sock
            self._loop = asyncio.get_running_loop()
            self._resume_accepting()
        except OSError as exc:
            self._lock.release()
            raise ControlError(
                f"cannot create the control socket {self.path}: {exc.strerror or exc} (service.socket_path)"
            ) from exc
        except BaseException:
            self._lock.release()
            raise

    async def close(self) -> None:
        self._pause_accepting()
        if self._retry is not None:
            self._retry.cancel()
        listener, self._listener = self._listener, None
        if listener is not None:
            listener.close()
        for task in self._connecting:
            task.cancel()
        await asyncio.gather(*self._connecting, return_exceptions=True)
        conns = list(self._open)
        tasks = [c._task for c in conns if c._task is not None]
        for c in conns:
            c.close()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        with contextlib.suppress(OSError):
            st = os.stat(self.path)
            if stat.S_ISSOCK(st.st_mode) and (st.st_dev, st.st_ino) == self._socket_id:
                self.path.unlink()
        self._socket_id = None
        self._lock.release()

    # accepting --------------------------------------------------------------------
    #
    # Our own accept loop, not asyncio's: asyncio accepts a batch per wake-up and makes the
    # transports (and closes evicted ones) only loop iterations later, so fds pile up beyond any
    # cap until accept() fails with EMFILE. Here every fd counts from accept() to connection_lost,
    # and accepting pauses (the kernel queues the rest) while cap + ACCEPT_SLACK are in use.

    def _room(self) -> bool:
        return self._pending + len(self._open) < self.connection_cap + ACCEPT_SLACK

    def _resume_accepting(self) -> None:
        if self._listener is not None and self._loop is not None and not self._accepting and self._room():
            self._loop.add_reader(self._listener.fileno(), self._accept)
            self._accepting = True

    def _pause_accepting(self) -> None:
        if self._accepting and self._listener is not None and self._loop is not None:
            self._loop.remove_reader(self._listener.fileno())
        self._accepting = False

    def _accept(self) -> None:
        assert self._listener is not None and self._loop is not None
        for _ in range(ACCEPT_SLACK):
            if not self._room():
                self._pause_accepting()  # resumed when a connection's fd is closed
                return
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    self.log("control.accept_failed", level="warning", errno=exc.errno, error=exc.strerror or str(exc))
                    self._pause_accepting()
                    self._retry = self._loop.call_later(ACCEPT_RETRY_S, self._resume_accepting)
                return  # anything else (ECONNABORTED): that client has gone already
            sock.setblocking(False)
            self._pending += 1
            task = self._loop.create_task(self._connect(sock))
            self._connecting.add(task)
            task.add_done_callback(self._connecting.discard)

    async def _connect(self, sock: socket.socket) -> None:
        assert self._loop is not None
        try:
            await self._loop.connect_accepted_socket(lambda: Connection(self), sock)
        except OSError:
            sock.close()
        except asyncio.CancelledError:
            sock.close()
            raise
        finally:
            self._pending -= 1
            self._resume_accepting()

    # connections ------------------------------------------------------------------

    @property
    def connections(self) -> int:
        return len(self._conns)

    def admit(self, conn: Connection) -> None:
        """Admit a new connection, closing the longest-idle one when the cap is reached."""
        self._open.add(conn)
        self.stats["accepted"] += 1
        if len(self._conns) >= self.connection_cap:
            victim = self._victim()
            if victim is None:  # every slot is carrying out a request (or about to)
                self.stats["refused"] += 1
                self.log("control.full", level="warning", connections=len(self._conns), cap=self.connection_cap)
                conn.close(f"too many requests in progress ({self.connection_cap} connections); try again")
                return
            self.stats["evicted"] += 1
            self.log("control.evicted", level="warning", cap=self.connection_cap)
            victim.close(f"closed to make room for a newer connection ({self.connection_cap} at most)")
        self._conns[conn] = None
        self._idle_order[conn] = None
        self.stats["peak"] = max(self.stats["peak"], len(self._conns))
        conn.arm_timer()

    def _victim(self) -> Connection | None:
        """The longest-idle connection with nothing on its way in; one with half a line only if
        there is no silent one (so a flood of silent connections never costs a pilot's request)."""
        partial = None
        for c in self._idle_order:
            if c.pending_bytes():
                continue  # a request that has arrived but has not been read yet
            if not c.has_partial_line():
                return c
            partial = partial or c
        return partial

    def busy(self, conn: Connection) -> None:
        self._idle_order.pop(conn, None)

    def idle(self, conn: Connection) -> None:
        if conn in self._conns:
            self._idle_order[conn] = None
            self._idle_order.move_to_end(conn)

    def forget(self, conn: Connection) -> None:
        self._conns.pop(conn, None)
        self._idle_order.pop(conn, None)

    def closed(self, conn: Connection) -> None:
        """``conn``'s fd is closed: forget it and accept again if that made room."""
        self.forget(conn)
        self._open.discard(conn)
        self._resume_accepting()


def _connection_cap(max_connections: int) -> int:
    """``service.max_connections``, but never so many that accept() could hit the fd limit.

    The soft RLIMIT_NOFILE is raised to the hard one first; the cap leaves FD_RESERVE fds for the
    daemon's own files and ACCEPT_SLACK for sockets accepted to evict (or refuse) at the cap.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != soft:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
            soft = hard
    if soft == resource.RLIM_INFINITY:
        return max_connections
    return max(1, min(max_connections, soft - FD_RESERVE - ACCEPT_SLACK))
