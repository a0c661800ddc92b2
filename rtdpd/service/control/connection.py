"""One client of the control socket: request lines in, one reply line for each, in order.

A connection runs one request at a time and buffers the next (up to a limit, then it stops
reading); one that sends no complete request within ``service.idle_timeout_s``, or does not read
its replies, is closed. :meth:`Connection.alive` is the peer check a command that changes
something asks first: a client that has hung up is never answered by a change it cannot see.
The journal's ``control.*`` lines name the peer (its pid and uid, from SO_PEERCRED).
"""

from __future__ import annotations

import asyncio
import fcntl
import select
import socket
import struct
import termios
from typing import TYPE_CHECKING

from rtdpd.service.control.commands import handle_request
from rtdpd.service.control.protocol import MAX_REQUEST_BYTES, Reply, encode_reply

if TYPE_CHECKING:
    from rtdpd.service.control.server import ControlServer

_READ_BUFFER_LIMIT = 64 * 1024  # pipelined requests buffered per connection before reading pauses
_HUNG_UP = select.POLLHUP | select.POLLERR | getattr(select, "POLLRDHUP", 0)


def _pending_bytes(transport: asyncio.BaseTransport) -> int:
    """Bytes the kernel holds unread for this connection (a request on its way in)."""
    sock = transport.get_extra_info("socket")
    try:
        return int(struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0])
    except (OSError, AttributeError, ValueError):
        return 0


def _hung_up(transport: asyncio.BaseTransport) -> bool:
    """True once the peer has closed (or shut down writing): the kernel knows before we read the EOF."""
    sock = transport.get_extra_info("socket")
    try:
        p = select.poll()
        p.register(sock.fileno(), _HUNG_UP)
        return any(ev & _HUNG_UP for _, ev in p.poll(0))
    except (OSError, AttributeError, ValueError):
        return True


def _peer(transport: asyncio.BaseTransport) -> str | None:
    """The connected process (SO_PEERCRED) as the journal names it: who sent a refused request."""
    sock = transport.get_extra_info("socket")
    size = struct.calcsize("3i")
    try:
        pid, uid, _gid = struct.unpack("3i", sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, size))
    except (OSError, AttributeError, ValueError, struct.error):
        return None
    return f"pid {pid} uid {uid}"


class Connection(asyncio.Protocol):
    """One client: buffers request lines, runs one at a time, writes one reply line for each."""

    def __init__(self, server: ControlServer) -> None:
        self._server = server
        self._transport: asyncio.Transport | None = None
        self._buf = bytearray()
        self._discarding = False  # inside a line already refused as too long
        self._reading_paused = False
        self._writable = asyncio.Event()
        self._writable.set()
        self._timer: asyncio.TimerHandle | None = None
        self._task: asyncio.Task[None] | None = None
        self.peer: str | None = None  # who is on the other end, for the journal
        self.executing = False
        self.eof = False
        self.lost = False
        self.shut = False

    # asyncio callbacks -------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        self.peer = _peer(transport)
        self._server.admit(self)

    def data_received(self, data: bytes) -> None:
        if self.shut:
            return
        self._buf += data
        if len(self._buf) > _READ_BUFFER_LIMIT and not self._reading_paused and self._transport is not None:
            self._transport.pause_reading()
            self._reading_paused = True
        self._pump()

    def eof_received(self) -> bool:
        self.eof = True
        if self._task is None:
            self._pump()
        return True  # we close the transport once the buffered requests are done

    def connection_lost(self, exc: Exception | None) -> None:
        self.lost = True
        self._writable.set()
        self._cancel_timer()
        self._server.closed(self)  # its fd is closed now

    def pause_writing(self) -> None:
        self._writable.clear()

    def resume_writing(self) -> None:
        self._writable.set()

    # ours ------------------------------------------------------------------------

    def _log(self, event: str, **fields: object) -> None:
        """The server's (throttled) log, each line naming the peer that sent the request."""
        self._server.log(event, peer=self.peer, **fields)

    def alive(self) -> bool:
        t = self._transport
        return not (self.eof or self.lost or self.shut or t is None or t.is_closing() or _hung_up(t))

    def has_partial_line(self) -> bool:
        return bool(self._buf) and not self._discarding

    def pending_bytes(self) -> int:
        return 0 if self._transport is None else _pending_bytes(self._transport)

    def arm_timer(self) -> None:
        self._cancel_timer()
        self._timer = asyncio.get_running_loop().call_later(self._server.idle_timeout_s, self._idle_expired)

    def _cancel_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _idle_expired(self) -> None:
        self._server.stats["idle_closed"] += 1
        self.close(f"no request within {self._server.idle_timeout_s:g} s; closing (service.idle_timeout_s)")

    def close(self, note: str | None = None) -> None:
        """Close now, with a last line saying why; abort if the client is not reading (frees the fd)."""
        if self.shut:
            return
        self.shut = True
        self._cancel_timer()
        self._server.forget(self)
        t = self._transport
        if t is None or t.is_closing():
            return
        if note is not None and not self.eof and self._writable.is_set():
            t.write(encode_reply({"ok": False, "error": note}))
        if t.get_write_buffer_size():
            t.abort()
        else:
            t.close()

    def _pump(self) -> None:
        """Start the next complete request line if none is in progress."""
        if self._task is not None or self.shut or self.lost:
            return
        if self._discarding:
            nl = self._buf.find(b"\n")
            if nl < 0:
                self._buf.clear()
            else:
                del self._buf[: nl + 1]
                self._discarding = False
        line: bytes | None
        nl = self._buf.find(b"\n", 0, MAX_REQUEST_BYTES + 1)
        if nl >= 0:
            line = bytes(self._buf[:nl])
            del self._buf[: nl + 1]
        elif len(self._buf) > MAX_REQUEST_BYTES:
            line = None  # refused; what follows its newline is the next request
            end = self._buf.find(b"\n", MAX_REQUEST_BYTES)
            if end < 0:
                self._buf.clear()
                self._discarding = True
            else:
                del self._buf[: end + 1]
        else:
            if self.eof:  # nothing complete left and nothing more coming
                self.close()
            return
        if self._reading_paused and len(self._buf) < _READ_BUFFER_LIMIT // 2 and self._transport is not None:
            self._transport.resume_reading()
            self._reading_paused = False
        self._cancel_timer()
        if line is not None:  # in progress from now on: never the one evicted to make room
            self.executing = True
            self._server.busy(self)
        self._task = asyncio.get_running_loop().create_task(self._serve(line))

    async def _serve(self, line: bytes | None) -> None:
        try:
            if line is None:
                reply: Reply = {"ok": False, "error": f"request longer than {MAX_REQUEST_BYTES} bytes"}
            else:
                try:
                    reply = await handle_request(
                        self._server.daemon,
                        line,
                        log=self._log,
                        client_alive=self.alive,
                        before_execute=self._server.before_execute,
                    )
                finally:
                    self.executing = False
                    self._server.idle(self)
            if self.shut or self.lost:
                return
            if self.alive():
                try:
                    data = encode_reply(reply)
                except (TypeError, ValueError) as exc:  # a status the encoder cannot write
                    self._server.log(
                        "control.internal_error", level="error", cmd="reply", error=str(exc)[:300], where="encode"
                    )
                    data = encode_reply({"ok": False, "error": "internal error: the reply cannot be encoded; logged"})
                assert self._transport is not None
                self._transport.write(data)
                if not self._writable.is_set():
                    try:
                        await asyncio.wait_for(self._writable.wait(), self._server.idle_timeout_s)
                    except TimeoutError:  # not reading its replies: free the slot
                        self._server.log("control.slow_reader", level="warning", timeout_s=self._server.idle_timeout_s)
                        self.close()
                        return
        finally:
            self._task = None
        if not (self.shut or self.lost):
            self.arm_timer()
            self._pump()
