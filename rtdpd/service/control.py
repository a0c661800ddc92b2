"""The control socket: newline-delimited JSON over a Unix socket (mode 0660).

Requests are objects with a ``cmd``; every field is validated before anything happens, and
a bad request gets ``{"ok": false, "error": "..."}`` naming the field, changing nothing.

    {"cmd": "mission.start", "lambda": 0.7, "goal": [250, 0], "alt": 10, "takeoff": true,
     "release_at_goal": false, "land": false, "return": false, "lambda_return": 0.9}
    {"cmd": "mission.goal", "goal": [300, 20]}      {"cmd": "mission.lambda", "lambda": 0.5}
    {"cmd": "mission.abort"}    {"cmd": "status"}    {"cmd": "gripper", "action": "release"}

The socket must stay usable for the pilot whatever else connects to it:

* every request gets exactly one reply line, whatever it contains: nesting deeper than
  :data:`MAX_DEPTH`, numbers longer than :data:`MAX_NUMBER_CHARS`, ``NaN``/``Infinity``, bytes
  that are not UTF-8, lines longer than :data:`MAX_REQUEST_BYTES` are refused by name, and an
  unexpected exception is one reply and one (throttled) log line, never a traceback per request;
* at most ``service.max_connections`` connections (never more than the fd limit allows, minus a
  reserve for the daemon's own files); a new connection beyond that closes the one that has been
  idle longest, so a flood of idle connections cannot lock the pilot out;
* a connection that sends no complete request within ``service.idle_timeout_s`` is closed;
* a command that changes something is not carried out once its client has gone (it gave up
  waiting, so nobody would see the result); ``mission.abort`` always is;
* a lock file beside the socket (``<socket>.lock``, holding the pid) keeps a second
  ``rtdpd serve`` from taking the socket away from a live daemon.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import errno
import fcntl
import json
import logging
import math
import os
import re
import resource
import select
import socket
import stat
import struct
import termios
import time
import traceback
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.errors import ControlError, DaemonConflict, RequestError, RtdpdError
from rtdpd.logtypes import Log

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

MAX_REQUEST_BYTES = 4096
MAX_DEPTH = 16
MAX_NUMBER_CHARS = 20
FD_RESERVE = 64  # the daemon's own files, MAVSDK, serial ports
ACCEPT_SLACK = 16  # sockets beyond the cap, accepted only to evict an idle one (or to refuse them)
LISTEN_BACKLOG = 1024  # the kernel's queue (costs no fd): a pilot's connect waits in it, not refused
ACCEPT_RETRY_S = 1.0  # after accept() itself failed (EMFILE from elsewhere in the daemon)
_READ_BUFFER_LIMIT = 64 * 1024  # pipelined requests buffered per connection before reading pauses
_HUNG_UP = select.POLLHUP | select.POLLERR | getattr(select, "POLLRDHUP", 0)

Hook = Callable[[str], Awaitable[None]]

_stdlib_log = logging.getLogger("rtdpd.control")


def _default_log(event: str, **fields: Any) -> None:
    """Fallback when no ``log`` is given: one stdlib line, so internal errors are never silent."""
    fields.pop("traceback", None)
    _stdlib_log.warning("%s %s", event, " ".join(f"{k}={v!r}" for k, v in fields.items()))


def _show(v: Any, limit: int = 60) -> str:
    """A value quoted in an error message, cut short: a 4 kB value must not make a 4 kB error."""
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 3] + "..."


# --------------------------------------------------------------------------- parsing


class _Constant:
    """``NaN``/``Infinity`` from a request: not a number, so every numeric check refuses it by field."""

    def __init__(self, literal: str) -> None:
        self.literal = literal

    def __repr__(self) -> str:
        return self.literal


def _parse_int(s: str) -> int:
    """json's hook for integers: a 401-digit one would overflow the float checks further on."""
    if len(s.lstrip("-")) > MAX_NUMBER_CHARS:
        raise RequestError(f"number {_show(s, 30)} has {len(s.lstrip('-'))} digits; at most {MAX_NUMBER_CHARS}")
    return int(s)


def _parse_float(s: str) -> float:
    """json's hook for other numbers: no precision nobody can fly, and no 1e999 turned into inf."""
    mantissa = re.split("[eE]", s.lstrip("-"), maxsplit=1)[0]
    if len(mantissa.replace(".", "").lstrip("0")) > MAX_NUMBER_CHARS or len(s) > 2 * MAX_NUMBER_CHARS:
        raise RequestError(f"number {_show(s, 30)} is too long; at most {MAX_NUMBER_CHARS} significant digits")
    v = float(s)
    if not math.isfinite(v):
        raise RequestError(f"number {_show(s, 30)} is out of range")
    return v


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """Refuse a key given twice: which one the daemon would obey is not obvious to whoever sent it."""
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise RequestError(f"field {_show(k, 40)} is given twice")
        out[k] = v
    return out


# A string runs to its closing quote or to the end of the line: never a restart, never quadratic.
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"?', re.DOTALL)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")


def _check_depth(text: str) -> None:
    """Refuse deep nesting before json sees it: its decoder recurses once per level."""
    depth = 0
    for ch in _NOT_BRACKET.sub("", _STRING.sub("", text)):
        depth += 1 if ch in "[{" else -1
        if depth > MAX_DEPTH:
            raise RequestError(f"request is nested deeper than {MAX_DEPTH} levels")


def parse_request(raw: bytes) -> dict[str, Any]:
    """One request line as a dict, or :class:`RequestError` saying what is wrong with it."""
    if len(raw) > MAX_REQUEST_BYTES:
        raise RequestError(f"request longer than {MAX_REQUEST_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RequestError(f"request is not JSON: not UTF-8 (byte {exc.start})") from exc
    if not text.strip():
        raise RequestError("request is empty: send one JSON object per line")
    _check_depth(text)
    try:
        req = json.loads(
            text, parse_int=_parse_int, parse_float=_parse_float, parse_constant=_Constant, object_pairs_hook=_object
        )
    except json.JSONDecodeError as exc:
        raise RequestError(f"request is not JSON: {exc}") from exc
    if not isinstance(req, dict):
        raise RequestError("request must be a JSON object")
    return req


# --------------------------------------------------------------------------- fields


def _number(req: dict[str, Any], key: str, lo: float, hi: float, default: float | None = None) -> float:
    if key not in req:
        if default is None:
            raise RequestError(f"'{key}' is required")
        return default
    v = req[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RequestError(f"'{key}' must be a finite number, got {_show(v)}")
    if not lo <= v <= hi:
        raise RequestError(f"'{key}' must be within [{lo:g}, {hi:g}], got {_show(v)}")
    return float(v)


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _goal(req: dict[str, Any], daemon: Daemon) -> tuple[float, float]:
    if "goal_gps" in req:
        if "goal" in req:
            raise RequestError("give 'goal' or 'goal_gps', not both")
        gps = req["goal_gps"]
        if not isinstance(gps, list) or len(gps) != 2 or not all(_finite(v) for v in gps):
            raise RequestError(f"'goal_gps' must be [latitude_deg, longitude_deg], got {_show(gps)}")
        if not (-90.0 <= gps[0] <= 90.0 and -180.0 <= gps[1] <= 180.0):
            raise RequestError(f"'goal_gps' is not a position on Earth: {_show(gps)}")
        north, east = daemon.goal_from_gps(float(gps[0]), float(gps[1]))
        if math.hypot(north, east) > 100_000:
            raise RequestError(f"'goal_gps' is {math.hypot(north, east) / 1000:.0f} km away; at most 100 km")
        return north, east
    g = req.get("goal")
    if not isinstance(g, list) or len(g) != 2:
        raise RequestError(f"'goal' must be [north_m, east_m], got {_show(g)}")
    out = []
    for i, v in enumerate(g):
        if not _finite(v) or abs(v) > 100_000:
            raise RequestError(f"'goal[{i}]' must be a finite number of metres (|x| <= 100 km), got {_show(v)}")
        out.append(float(v))
    return out[0], out[1]


def _flag(req: dict[str, Any], key: str) -> bool:
    v = req.get(key, False)
    if not isinstance(v, bool):
        raise RequestError(f"'{key}' must be true or false, got {_show(v)}")
    return v


_KEYS = {
    "mission.start": {"cmd", "lambda", "goal", "goal_gps", "alt", "takeoff", "release_at_goal", "land"}
    | {"return", "lambda_return"},
    "mission.goal": {"cmd", "goal", "goal_gps"},
    "mission.lambda": {"cmd", "lambda"},
    "mission.abort": {"cmd"},
    "status": {"cmd"},
    "gripper": {"cmd", "action", "force"},
}


def _command(req: dict[str, Any]) -> str:
    """The request's ``cmd``, checked, and its fields checked against that command's."""
    if "cmd" not in req:
        raise RequestError(f"'cmd' is required; one of {', '.join(_KEYS)}")
    cmd = req["cmd"]
    if not isinstance(cmd, str):
        raise RequestError(f"'cmd' must be a string, one of {', '.join(_KEYS)}; got {_show(cmd)}")
    if cmd not in _KEYS:
        raise RequestError(f"unknown cmd {_show(cmd)}; one of {', '.join(_KEYS)}")
    unknown = sorted(set(req) - _KEYS[cmd])
    if unknown:
        names = ", ".join(k if len(k) <= 40 else k[:37] + "..." for k in unknown[:10])
        more = f" and {len(unknown) - 10} more" if len(unknown) > 10 else ""
        raise RequestError(f"unknown field(s) for {cmd}: {names}{more}")
    return cmd


# --------------------------------------------------------------------------- one request


class _ClientGone(Exception):
    """The client closed its connection before its command was carried out."""


async def handle_request(
    daemon: Daemon,
    raw: bytes,
    *,
    log: Log | None = None,
    client_alive: Callable[[], bool] | None = None,
    before_execute: Hook | None = None,
    origin: str = "the control socket",
    on_error: Callable[[BaseException], None] | None = None,
) -> dict[str, Any]:
    """Validate and carry out one request; never raises, always returns a reply.

    ``origin`` names who asked in an abort's reason; ``on_error(exc)`` hears the exception behind
    a refusal (the ground-station commands tell a bad parameter from a refusal in this state).

    ``client_alive`` is asked right before a command that changes something; when it says the
    client has gone the command is skipped and logged (``mission.abort`` runs regardless).
    ``before_execute(cmd)`` runs between validation and execution (tests pause there).
    """
    log = log or _default_log
    cmd = "?"

    async def ready(changes: bool = True) -> None:
        if before_execute is not None:
            await before_execute(cmd)
        if changes and client_alive is not None and not client_alive():
            raise _ClientGone

    try:
        req = parse_request(raw)
        cmd = _command(req)
        if cmd == "status":
            await ready(changes=False)
            return {"ok": True, "status": daemon.status()}
        if cmd == "mission.start":
            # imported here so that the CLI's client (request) does not load the daemon stack
            from rtdpd.service.daemon import MissionRequest

            mreq = MissionRequest(
                lam=_number(req, "lambda", 0.0, 1.0, daemon.cfg.planner.default_lambda),
                goal_ne_m=_goal(req, daemon),
                altitude_m=_number(req, "alt", 1.0, 500.0, daemon.cfg.service.takeoff_altitude_m),
                takeoff=_flag(req, "takeoff"),
                release_at_goal=_flag(req, "release_at_goal"),
                land=_flag(req, "land"),
                return_home=_flag(req, "return"),
                lambda_return=_number(req, "lambda_return", 0.0, 1.0) if "lambda_return" in req else None,
            )
            if mreq.lambda_return is not None and not mreq.return_home:
                raise RequestError("'lambda_return' needs 'return': true (it is the return leg's λ)")
            await ready()
            await daemon.check_battery(mreq)  # refuses, with both numbers, a mission the battery cannot fly
            daemon.start_mission(mreq)
            return {"ok": True, "state": daemon.state.value}
        if cmd == "mission.goal":
            goal = _goal(req, daemon)
            await ready()
            daemon.set_goal(goal)
            return {"ok": True}
        if cmd == "mission.lambda":
            lam = _number(req, "lambda", 0.0, 1.0)
            await ready()
            daemon.set_lambda(lam)
            return {"ok": True}
        if cmd == "mission.abort":
            await ready(changes=False)  # an abort is carried out even for a client that has gone
            said = await daemon.abort(f"abort requested over {origin}")
            return {"ok": True, "state": daemon.state.value, **({"result": said} if isinstance(said, str) else {})}
        action = req.get("action")
        if not isinstance(action, str) or action not in ("grab", "release", "status"):
            raise RequestError(f"'action' must be grab, release or status, got {_show(action)}")
        force = _flag(req, "force")  # a release in flight drops the payload: refused without it
        await ready(changes=action != "status")
        return {"ok": True, **(await daemon.gripper_command(action, force=force))}
    except _ClientGone:
        log(
            "control.dropped",
            level="warning",
            cmd=cmd,
            reason="the client closed its connection before it was carried out",
        )
        return {"ok": False, "error": f"{cmd} not carried out: the client closed its connection first"}
    except (RtdpdError, ValueError) as exc:  # RequestError, MissionRefused, GripperError, InvalidArgument
        if on_error is not None:
            on_error(exc)
        log("control.refused", level="warning", cmd=cmd, error=str(exc)[:300])
        return {"ok": False, "error": str(exc)}
    except Exception as exc:  # any bug anywhere below: one reply, one log line, the socket keeps serving
        if on_error is not None:
            on_error(exc)
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(frame.filename).name}:{frame.lineno} in {frame.name}"
        log(
            "control.internal_error",
            level="error",
            cmd=cmd,
            error=f"{type(exc).__name__}: {exc}"[:300],
            where=where,
            traceback="".join(traceback.format_exception(exc))[-4000:],
        )
        return {"ok": False, "error": f"internal error handling {cmd}: {type(exc).__name__} at {where}; logged"}


def _jsonable(o: Any) -> Any:
    item = getattr(o, "item", None)  # numpy scalars
    return item() if callable(item) else str(o)


def _line(reply: dict[str, Any]) -> bytes:
    return (json.dumps(reply, default=_jsonable) + "\n").encode()


# --------------------------------------------------------------------------- the server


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


class _Connection(asyncio.Protocol):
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
        self.executing = False
        self.eof = False
        self.lost = False
        self.shut = False

    # asyncio callbacks -------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        self._server._open.add(self)
        self._server._admit(self)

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
        self._server._forget(self)
        self._server._open.discard(self)  # its fd is closed now
        self._server._resume_accepting()

    def pause_writing(self) -> None:
        self._writable.clear()

    def resume_writing(self) -> None:
        self._writable.set()

    # ours ------------------------------------------------------------------------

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
        self._server._forget(self)
        t = self._transport
        if t is None or t.is_closing():
            return
        if note is not None and not self.eof and self._writable.is_set():
            t.write(_line({"ok": False, "error": note}))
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
            self._server._busy(self)
        self._task = asyncio.get_running_loop().create_task(self._serve(line))

    async def _serve(self, line: bytes | None) -> None:
        try:
            if line is None:
                reply: dict[str, Any] = {"ok": False, "error": f"request longer than {MAX_REQUEST_BYTES} bytes"}
            else:
                try:
                    reply = await handle_request(
                        self._server.daemon,
                        line,
                        log=self._server._log,
                        client_alive=self.alive,
                        before_execute=self._server.before_execute,
                    )
                finally:
                    self.executing = False
                    self._server._idle(self)
            if self.shut or self.lost:
                return
            if self.alive():
                try:
                    data = _line(reply)
                except (TypeError, ValueError) as exc:  # a status the encoder cannot write
                    self._server._log(
                        "control.internal_error", level="error", cmd="reply", error=str(exc)[:300], where="encode"
                    )
                    data = _line({"ok": False, "error": "internal error: the reply cannot be encoded; logged"})
                assert self._transport is not None
                self._transport.write(data)
                if not self._writable.is_set():
                    try:
                        await asyncio.wait_for(self._writable.wait(), self._server.idle_timeout_s)
                    except TimeoutError:  # not reading its replies: free the slot
                        self._server._log("control.slow_reader", level="warning", timeout_s=self._server.idle_timeout_s)
                        self.close()
                        return
        finally:
            self._task = None
        if not (self.shut or self.lost):
            self.arm_timer()
            self._pump()


class ControlServer:
    """The control socket of one daemon; see the module docstring for what it protects against."""

    def __init__(self, daemon: Daemon, path: str | Path | None = None, *, log: Log | None = None) -> None:
        self.daemon = daemon
        self.path = Path(path if path is not None else daemon.cfg.service.socket_path)
        self.lock_path = self.path.with_name(self.path.name + ".lock")
        self._log = _Throttle(log or _default_log)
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
        self._open: set[_Connection] = set()  # every fd of ours, until connection_lost (closing ones too)
        self._connecting: set[asyncio.Task[None]] = set()
        self._lock_fd: int | None = None
        self._socket_id: tuple[int, int] | None = None
        self._conns: dict[_Connection, None] = {}
        self._idle_order: collections.OrderedDict[_Connection, None] = collections.OrderedDict()

    # the lock ---------------------------------------------------------------------

    def acquire(self) -> None:
        """Take ``<socket>.lock`` (or raise :class:`DaemonConflict`); ``serve`` calls this before
        connecting to the autopilot, so a second daemon never touches the vehicle or the socket."""
        if self._lock_fd is not None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise ControlError(
                f"cannot create the lock file {self.lock_path}: {exc.strerror or exc} (service.socket_path)"
            ) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise DaemonConflict(
                    f"another rtdpd serve (pid {pid}) owns {self.path}; stop it first (systemctl stop rtdpd)"
                ) from exc
            raise ControlError(f"cannot lock {self.lock_path}: {exc.strerror or exc}") from exc
        # Never unlinked: removing a lock file lets two daemons lock two different files.
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def _release(self) -> None:
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            os.close(fd)  # releases the flock

    def _check_nobody_listens(self) -> None:
        """Something answering on the path without our lock (an older daemon): leave it alone."""
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            probe.setblocking(False)
            try:
                probe.connect(str(self.path))
            except (FileNotFoundError, ConnectionRefusedError, NotADirectoryError):
                return  # nothing there, or a stale socket file from a daemon that died
            except BlockingIOError:
                pass  # alive, its backlog full
            except OSError:
                return
        raise DaemonConflict(
            f"a process that holds no {self.lock_path.name} already listens on {self.path}; "
            "stop it first (systemctl stop rtdpd)"
        )

    # lifecycle --------------------------------------------------------------------

    async def start(self) -> None:
        self.acquire()
        try:
            self._check_nobody_listens()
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
            self._release()
            raise ControlError(
                f"cannot create the control socket {self.path}: {exc.strerror or exc} (service.socket_path)"
            ) from exc
        except BaseException:
            self._release()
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
        self._release()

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
                    self._log("control.accept_failed", level="warning", errno=exc.errno, error=exc.strerror or str(exc))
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
            await self._loop.connect_accepted_socket(lambda: _Connection(self), sock)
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

    def _admit(self, conn: _Connection) -> None:
        """Admit a new connection, closing the longest-idle one when the cap is reached."""
        self.stats["accepted"] += 1
        if len(self._conns) >= self.connection_cap:
            victim = self._victim()
            if victim is None:  # every slot is carrying out a request (or about to)
                self.stats["refused"] += 1
                self._log("control.full", level="warning", connections=len(self._conns), cap=self.connection_cap)
                conn.close(f"too many requests in progress ({self.connection_cap} connections); try again")
                return
            self.stats["evicted"] += 1
            self._log("control.evicted", level="warning", cap=self.connection_cap)
            victim.close(f"closed to make room for a newer connection ({self.connection_cap} at most)")
        self._conns[conn] = None
        self._idle_order[conn] = None
        self.stats["peak"] = max(self.stats["peak"], len(self._conns))
        conn.arm_timer()

    def _victim(self) -> _Connection | None:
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

    def _busy(self, conn: _Connection) -> None:
        self._idle_order.pop(conn, None)

    def _idle(self, conn: _Connection) -> None:
        if conn in self._conns:
            self._idle_order[conn] = None
            self._idle_order.move_to_end(conn)

    def _forget(self, conn: _Connection) -> None:
        self._conns.pop(conn, None)
        self._idle_order.pop(conn, None)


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


def request(path: str | Path, payload: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
    """Blocking client for the CLI: one request, one reply."""
    return exchange(path, (json.dumps(payload) + "\n").encode(), timeout_s)


def exchange(path: str | Path, line: bytes, timeout_s: float = 10.0) -> dict[str, Any]:
    """Send one request line as it is, return the reply (``request`` for JSON payloads; tests
    send hostile bytes).

    It never half-closes (``shutdown(SHUT_WR)``) its socket: the daemon takes a closed write side
    for a client that has gone and would not carry out the command.
    """
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout_s)
            deadline = clock.now() + timeout_s
            while True:
                try:
                    s.connect(str(path))
                    break
                except BlockingIOError as exc:  # the daemon's listen queue is full (a flood): wait our turn
                    if clock.now() > deadline:
                        raise TimeoutError(errno.ETIMEDOUT, "timed out waiting for the daemon to accept") from exc
                    time.sleep(0.005)
            s.sendall(line)
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
    except FileNotFoundError as exc:
        raise ControlError(f"no daemon socket at {path}: is 'rtdpd serve' running? (service.socket_path)") from exc
    except PermissionError as exc:
        raise ControlError(f"no permission to use {path}: add yourself to the daemon's group") from exc
    except OSError as exc:
        raise ControlError(f"cannot talk to the daemon at {path}: {exc.strerror or exc}") from exc
    try:
        return dict(json.loads(buf))
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise ControlError(f"the daemon at {path} sent no valid reply") from exc
