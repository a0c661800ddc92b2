"""The payload gripper: one small interface, one backend per kind of hardware.

In the manner of python-can's interfaces, :class:`Gripper` is the interface and the backend is
chosen by ``gripper.backend`` (:func:`open_gripper`):

* ``serial`` — an EPM driven by an Arduino over USB serial (the paper's Section 5): a line
  protocol (default ``GRAB\\n`` / ``RELEASE\\n`` / ``STATUS\\n`` answered ``OK ...`` or
  ``ERR ...``), a reply timeout, and reopening of the port after an unplug;
* ``mavlink`` — MAV_CMD_DO_GRIPPER through MAVSDK, for a gripper wired to the autopilot;
* ``virtual`` — an EPM in memory for daemon tests: it succeeds with the configured settle
  times, records the commands it got, and can be told to fail or be unplugged;
* ``none`` — no gripper: commands are refused with an error that says so.

Every call is a coroutine and blocking serial I/O runs in a worker thread, so a slow or
unplugged port never stalls the caller's event loop. The EPM's settle times (it needs about
0.75 s to magnetise and 1.2 s to release) come back with the result for the caller to wait.
``await gripper.open()`` at start opens the port and asks STATUS, so a missing or silent
gripper is found on the ground, not at the goal.
"""

from __future__ import annotations

import abc
import asyncio
import collections
import contextlib
import enum
import errno
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from rtdpd.config import GripperConfig
from rtdpd.errors import GripperError
from rtdpd.io.device import Device, DeviceHealth

__all__ = [
    "DeviceHealth",
    "Gripper",
    "GripperError",
    "GripperResult",
    "GripperState",
    "MavlinkGripper",
    "NoGripper",
    "SerialGripper",
    "VirtualGripper",
    "open_gripper",
]

try:  # POSIX serial ports report some unplugs through termios, not OSError
    import termios

    _PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, ValueError, TypeError, termios.error)
except ImportError:  # pragma: no cover - Windows
    _PORT_ERRORS = (OSError, ValueError, TypeError)

# An Arduino resets when its port is opened and its bootloader ignores the first second or
# two of input, so the STATUS asked at start gets this many reply timeouts before it fails.
_OPEN_ATTEMPTS = 3


class GripperState(enum.Enum):
    GRABBED = "grabbed"
    RELEASED = "released"
    UNKNOWN = "unknown"
    ABSENT = "absent"


@dataclass(frozen=True)
class GripperResult:
    """What a command achieved: the new state, the device's words, and how long to wait
    before the payload can be trusted to be held (or gone); ``t_s`` is when (monotonic)."""

    state: GripperState
    reply: str
    settle_s: float
    confirmed: bool = True
    t_s: float = field(default_factory=time.monotonic)

    def age_s(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.t_s


class Gripper(Device):
    """The interface the daemon uses; subclasses implement the ``_open``/``_grab``/... halves.

    ``state`` is the last known state, ``latest`` the last successful result (with its time),
    ``health()`` whether the last command worked. Every failure is a :class:`GripperError`
    whose message says what to check, and is also recorded in ``health()``.
    ``open_timeout_s`` is the longest ``open()`` can take, for a caller's outer timeout.
    """

    open_timeout_s: float = 1.0

    def __init__(self, device: str, *, ok: bool = False) -> None:
        super().__init__(device, ok=ok)
        self.state = GripperState.UNKNOWN
        self.latest: GripperResult | None = None

    async def _do(self, step: Callable[[], Awaitable[GripperResult]], context: str = "") -> GripperResult:
        try:
            result = await step()
        except GripperError as exc:
            error = GripperError(f"{context}{exc}") if context else exc
            self._health.failed(str(error))
            if error is exc:
                raise
            raise error from exc
        self.state, self.latest = result.state, result
        self._health.succeeded(result.t_s)
        return result

    async def open(self) -> GripperResult:
        """Reach the gripper and ask its state (the daemon's check at start)."""
        return await self._do(self._open, "gripper check at start failed: ")

    async def grab(self) -> GripperResult:
        return await self._do(self._grab)

    async def release(self) -> GripperResult:
        return await self._do(self._release)

    async def status(self) -> GripperResult:
        return await self._do(self._status)

    @abc.abstractmethod
    async def _open(self) -> GripperResult: ...

    @abc.abstractmethod
    async def _grab(self) -> GripperResult: ...

    @abc.abstractmethod
    async def _release(self) -> GripperResult: ...

    @abc.abstractmethod
    async def _status(self) -> GripperResult: ...

    async def close(self) -> None:
        return None


def _unescape(text: str) -> bytes:
    return text.encode().decode("unicode_escape").encode("latin-1")


def _state_word(reply: str) -> GripperState:
    word = reply.split()[0].lower() if reply else ""
    return {"grabbed": GripperState.GRABBED, "released": GripperState.RELEASED}.get(word, GripperState.UNKNOWN)


def reply_matches(line: str, ok_prefix: str, error_prefix: str, expect: GripperState | None) -> bool:
    """Whether ``line`` answers a command: a refusal (``ERR ...``) does; an ``OK`` answers a
    grab or release only when its state word is the one asked for (``OK GRABBED`` is no answer
    to RELEASE: a late reply to an earlier GRAB, or a magnet that held), any ``OK`` a status."""
    if line.startswith(error_prefix):
        return True
    if not line.startswith(ok_prefix):
        return False
    return expect is None or _state_word(line[len(ok_prefix) :].strip()) is expect


class SerialGripper(Gripper):
    """An EPM on an Arduino behind a serial port (pyserial)."""

    backend = "serial"

    def __init__(self, cfg: GripperConfig, serial_factory: Any = None) -> None:
        if not cfg.port:
            raise GripperError("gripper.port must name the serial device (e.g. /dev/ttyACM0) for the serial backend")
        super().__init__(f"gripper serial {cfg.port}")
        self.cfg = cfg
        self.open_timeout_s = _OPEN_ATTEMPTS * cfg.reply_timeout_s + 1.0  # + opening the port
        self._factory = serial_factory
        self._port: Any = None
        self._lock = threading.Lock()
        self._next_open = 0.0

    # Blocking half, run in a worker thread.

    def _open_port(self) -> Any:
        if self._port is not None:
            return self._port
        now = time.monotonic()
        if now < self._next_open:
            raise GripperError(
                f"gripper serial port {self.cfg.port} is unplugged; retrying in {self._next_open - now:.1f} s"
            )
        port: Any = None
        try:
            if self._factory is not None:
                port = self._factory(self.cfg)
            else:
                import serial

                port = serial.Serial(
                    self.cfg.port, self.cfg.baudrate, timeout=self.cfg.reply_timeout_s, write_timeout=1.0
                )
            port.reset_input_buffer()
        except _PORT_ERRORS as exc:  # serial.SerialException is an OSError
            if port is not None:
                with contextlib.suppress(*_PORT_ERRORS):
                    port.close()
            self._next_open = now + self.cfg.reopen_interval_s
            hint = "is the Arduino plugged in (gripper.port)?"
            if isinstance(exc, PermissionError) or getattr(exc, "errno", None) == errno.EACCES:
                hint = "permission denied: is the daemon's user in group dialout?"
            raise GripperError(f"cannot open gripper serial port {self.cfg.port}: {exc}; {hint}") from exc
        self._port = port
        return port

    def _drop(self) -> None:
        if self._port is not None:
            with contextlib.suppress(*_PORT_ERRORS):
                self._port.close()
        self._port = None
        self._next_open = time.monotonic() + self.cfg.reopen_interval_s

    def _transact(self, command: str, attempts: int = 1, expect: GripperState | None = None) -> str:
        """Send ``command`` and return the first line that answers it (see :func:`reply_matches`):
        input already waiting (a late answer to an earlier command, noise) is flushed before
        sending, and lines that do not answer this command are skipped and named if nothing does."""
        cfg = self.cfg
        with self._lock:
            heard: list[str] = []
            for _ in range(attempts):
                port = self._open_port()
                try:
                    port.reset_input_buffer()  # a late answer to an earlier command is not this one's
                    port.write(_unescape(command))
                    port.flush()
                    deadline = time.monotonic() + cfg.reply_timeout_s
                    line = b""
                    while time.monotonic() <= deadline:
                        chunk: bytes = port.readline()
                        line += chunk
                        if not line.endswith(b"\n"):
                            continue
                        text, line = line.decode(errors="replace").strip(), b""
                        if reply_matches(text, cfg.ok_prefix, cfg.error_prefix, expect):
                            return text
                        if text:
                            heard.append(text)
                except _PORT_ERRORS as exc:
                    self._drop()
                    raise GripperError(
                        f"gripper serial port {cfg.port} failed ({exc}); it will be reopened"
                    ) from exc
            raise GripperError(self._no_answer(command, attempts, expect, heard))

    def _no_answer(self, command: str, attempts: int, expect: GripperState | None, heard: list[str]) -> str:
        cfg, word = self.cfg, command.strip()
        if heard:
            last = heard[-1]
            if expect is not None and last.startswith(cfg.ok_prefix):
                return (f"gripper answered {word!r} with {last!r}, not {cfg.ok_prefix} {expect.name}: "
                        f"{'not released' if expect is GripperState.RELEASED else 'not grabbed'}")  # fmt: skip
            return (f"gripper answered {word!r} with an unknown line {last!r} "
                    f"(expected {cfg.ok_prefix!r} or {cfg.error_prefix!r})")  # fmt: skip
        tries = f" ({attempts} tries: an Arduino resets when its port opens)" if attempts > 1 else ""
        return (
            f"gripper on {cfg.port} did not answer {word!r} within "
            f"{cfg.reply_timeout_s:g} s (gripper.reply_timeout_s){tries}; "
            f"is its sketch running at gripper.baudrate {cfg.baudrate}?"
        )

    def _check(self, command: str, reply: str) -> str:
        cfg = self.cfg
        if reply.startswith(cfg.ok_prefix):
            return reply[len(cfg.ok_prefix) :].strip()
        raise GripperError(f"gripper refused {command.strip()!r}: {reply}")

    # Async half.

    async def _run(self, command: str, attempts: int = 1, expect: GripperState | None = None) -> str:
        reply = await asyncio.to_thread(self._transact, command, attempts, expect)
        return self._check(command, reply)

    async def _open(self) -> GripperResult:
        self._next_open = 0.0  # at start, try the port now whatever an earlier failure said
        reply = await self._run(self.cfg.status_command, _OPEN_ATTEMPTS)
        return GripperResult(_state_word(reply), reply, 0.0)

    async def _grab(self) -> GripperResult:
        reply = await self._run(self.cfg.grab_command, expect=GripperState.GRABBED)
        return GripperResult(GripperState.GRABBED, reply, self.cfg.magnetise_s)

    async def _release(self) -> GripperResult:
        reply = await self._run(self.cfg.release_command, expect=GripperState.RELEASED)
        return GripperResult(GripperState.RELEASED, reply, self.cfg.release_s)

    async def _status(self) -> GripperResult:
        reply = await self._run(self.cfg.status_command)
        return GripperResult(_state_word(reply), reply, 0.0)

    async def close(self) -> None:
        await asyncio.to_thread(self._drop)


class MavlinkGripper(Gripper):
    """MAV_CMD_DO_GRIPPER through MAVSDK's gripper plugin. MAVLink has no gripper state, so
    ``open()`` and ``status()`` report the last command, unconfirmed."""

    backend = "mavlink"

    def __init__(self, cfg: GripperConfig, system: Any) -> None:
        from mavsdk.plugins.gripper import Gripper as MavsdkGripper

        super().__init__(f"gripper mavlink instance {cfg.mavlink_instance}")
        self.cfg = cfg
        # The daemon holds MAVSDK's plain System; its asyncio wrapper (a test's) wraps one in ``_system``.
        self._plugin = MavsdkGripper(getattr(system, "_system", system))

    async def _send(self, grab: bool) -> GripperResult:
        from mavsdk.plugins.gripper import GripperError as MavsdkGripperError

        confirmed = True
        verb = "grab" if grab else "release"
        call = self._plugin.grab if grab else self._plugin.release
        try:
            await asyncio.to_thread(call, self.cfg.mavlink_instance)  # blocks until PX4's ACK or MAVSDK's timeout
            reply = "accepted"
        except MavsdkGripperError as exc:
            name = exc.result.name
            if name != "UNKNOWN":
                why = {
                    "FAILED": "the autopilot refused it (is gripper.mavlink_instance the gripper PX4 has?)",
                    "TIMEOUT": "no answer from the autopilot (is PX4's gripper enabled, PD_GRIPPER_EN?)",
                    "UNSUPPORTED": "the autopilot has no gripper support",
                    "BUSY": "the autopilot is busy with another command; try again",
                }.get(name, "")
                raise GripperError(
                    f"autopilot gripper {self.cfg.mavlink_instance} {verb}: {name}" + (f": {why}" if why else "")
                ) from exc
            # PX4 answers IN_PROGRESS first, which MAVSDK 4.1 reports as UNKNOWN: sent, not confirmed.
            reply, confirmed = "in progress (not confirmed)", False
        state = GripperState.GRABBED if grab else GripperState.RELEASED
        return GripperResult(state, reply, self.cfg.magnetise_s if grab else self.cfg.release_s, confirmed)

    async def _open(self) -> GripperResult:
        return await self._status()

    async def _grab(self) -> GripperResult:
        return await self._send(True)

    async def _release(self) -> GripperResult:
        return await self._send(False)

    async def _status(self) -> GripperResult:
        return GripperResult(self.state, "last command (MAVLink has no gripper state)", 0.0, confirmed=False)


class VirtualGripper(Gripper):
    """An EPM in memory (``gripper.backend: virtual``), for daemon tests without a pty.

    It answers like the serial EPM with the configured settle times and records every command
    that reached it in ``commands`` (``"GRAB"``, ``"RELEASE"``, ``"STATUS"``; a refused one
    too, one sent while unplugged not). ``fail_next(reason)`` makes the next command(s) answer
    ``ERR reason``; ``unplug()`` / ``replug()`` make it unreachable and back (an EPM keeps its
    state without power, so the payload stays as it was).
    """

    backend = "virtual"

    def __init__(self, cfg: GripperConfig | None = None, *, held: bool = False) -> None:
        super().__init__("gripper virtual")
        self.cfg = cfg if cfg is not None else GripperConfig(backend="virtual")
        self.commands: list[str] = []
        self.plugged = True
        self.held = held  # the magnet's true state, whatever the daemon believes
        self._failures: collections.deque[str] = collections.deque()

    def fail_next(self, reason: str = "coil open", times: int = 1) -> None:
        self._failures.extend([reason] * times)

    def unplug(self) -> None:
        self.plugged = False

    def replug(self) -> None:
        self.plugged = True

    def _answer(self, command: str) -> None:
        word = command.strip()
        if not self.plugged:
            raise GripperError(f"{self.device} is unplugged; is it plugged in? (tests: replug())")
        self.commands.append(word)
        if self._failures:
            raise GripperError(f"gripper refused {word!r}: {self.cfg.error_prefix} {self._failures.popleft()}")

    def _now(self) -> GripperState:
        return GripperState.GRABBED if self.held else GripperState.RELEASED

    async def _open(self) -> GripperResult:
        return await self._status()

    async def _grab(self) -> GripperResult:
        self._answer(self.cfg.grab_command)
        self.held = True
        return GripperResult(GripperState.GRABBED, "GRABBED", self.cfg.magnetise_s)

    async def _release(self) -> GripperResult:
        self._answer(self.cfg.release_command)
        self.held = False
        return GripperResult(GripperState.RELEASED, "RELEASED", self.cfg.release_s)

    async def _status(self) -> GripperResult:
        self._answer(self.cfg.status_command)
        return GripperResult(self._now(), self._now().name, 0.0)


class NoGripper(Gripper):
    """``gripper.backend: none``: there is nothing to grab with."""

    backend = "none"

    def __init__(self) -> None:
        super().__init__("gripper none", ok=True)
        self.state = GripperState.ABSENT

    async def _refuse(self) -> GripperResult:
        raise GripperError("no gripper is configured (gripper.backend: none)")

    async def _open(self) -> GripperResult:
        return await self._status()

    async def _grab(self) -> GripperResult:
        return await self._refuse()

    async def _release(self) -> GripperResult:
        return await self._refuse()

    async def _status(self) -> GripperResult:
        return GripperResult(GripperState.ABSENT, "no gripper configured", 0.0)


def open_gripper(cfg: GripperConfig, system: Any = None) -> Gripper:
    """The backend ``cfg.backend`` names (``system``: the MAVSDK system, for ``mavlink``),
    not yet opened: ``await gripper.open()`` checks it."""
    if cfg.backend == "serial":
        return SerialGripper(cfg)
    if cfg.backend == "mavlink":
        if system is None:
            raise GripperError("the mavlink gripper needs a connected vehicle")
        return MavlinkGripper(cfg, system)
    if cfg.backend == "virtual":
        return VirtualGripper(cfg)
    return NoGripper()
