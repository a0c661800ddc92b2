"""The payload gripper: one small interface, one backend per kind of hardware.

In the manner of python-can's interfaces, the backend is chosen by ``gripper.backend``:

* ``serial`` — an EPM driven by an Arduino over USB serial (the paper's Section 5): a line
  protocol (default ``GRAB\\n`` / ``RELEASE\\n`` / ``STATUS\\n`` answered ``OK ...`` or
  ``ERR ...``), a reply timeout, and reopening of the port after an unplug;
* ``mavlink`` — MAV_CMD_DO_GRIPPER through MAVSDK, for a gripper wired to the autopilot;
* ``none`` — no gripper: commands are refused with an error that says so.

Every call is a coroutine and blocking serial I/O runs in a worker thread, so a slow or
unplugged port never stalls the caller's event loop. The EPM's settle times (it needs about
0.75 s to magnetise and 1.2 s to release) come back with the result for the caller to wait.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

from rtdpd.config import GripperConfig
from rtdpd.errors import GripperError

try:  # POSIX serial ports report some unplugs through termios, not OSError
    import termios

    _PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, ValueError, TypeError, termios.error)
except ImportError:  # pragma: no cover - Windows
    _PORT_ERRORS = (OSError, ValueError, TypeError)


class GripperState(enum.Enum):
    GRABBED = "grabbed"
    RELEASED = "released"
    UNKNOWN = "unknown"
    ABSENT = "absent"


@dataclass(frozen=True)
class GripperResult:
    """What a command achieved: the new state, the device's words, and how long to wait
    before the payload can be trusted to be held (or gone)."""

    state: GripperState
    reply: str
    settle_s: float
    confirmed: bool = True


class Gripper(Protocol):
    async def grab(self) -> GripperResult: ...
    async def release(self) -> GripperResult: ...
    async def status(self) -> GripperResult: ...
    async def close(self) -> None: ...


def _unescape(text: str) -> bytes:
    return text.encode().decode("unicode_escape").encode("latin-1")


class SerialGripper:
    """An EPM on an Arduino behind a serial port (pyserial)."""

    def __init__(self, cfg: GripperConfig, serial_factory: Any = None) -> None:
        if not cfg.port:
            raise GripperError("gripper.port must name the serial device (e.g. /dev/ttyACM0) for the serial backend")
        self.cfg = cfg
        self._factory = serial_factory
        self._port: Any = None
        self._lock = threading.Lock()
        self._next_open = 0.0
        self.state = GripperState.UNKNOWN

    # Blocking half, run in a worker thread.

    def _open(self) -> Any:
        if self._port is not None:
            return self._port
        now = time.monotonic()
        if now < self._next_open:
            raise GripperError(
                f"gripper serial port {self.cfg.port} is unplugged; retrying in {self._next_open - now:.1f} s"
            )
        try:
            if self._factory is not None:
                port = self._factory(self.cfg)
            else:
                import serial

                port = serial.Serial(
                    self.cfg.port, self.cfg.baudrate, timeout=self.cfg.reply_timeout_s, write_timeout=1.0
                )
        except _PORT_ERRORS as exc:  # serial.SerialException is an OSError
            self._next_open = now + self.cfg.reopen_interval_s
            raise GripperError(
                f"cannot open gripper serial port {self.cfg.port}: {exc}; is the Arduino plugged in?"
            ) from None
        port.reset_input_buffer()
        self._port = port
        return port

    def _drop(self) -> None:
        if self._port is not None:
            with contextlib.suppress(*_PORT_ERRORS):
                self._port.close()
        self._port = None
        self._next_open = time.monotonic() + self.cfg.reopen_interval_s

    def _transact(self, command: str) -> str:
        with self._lock:
            port = self._open()
            try:
                port.reset_input_buffer()
                port.write(_unescape(command))
                port.flush()
                deadline = time.monotonic() + self.cfg.reply_timeout_s
                line = b""
                while not line.endswith(b"\n"):
                    if time.monotonic() > deadline:
                        raise GripperError(
                            f"gripper on {self.cfg.port} did not answer {command.strip()!r} within "
                            f"{self.cfg.reply_timeout_s:g} s (gripper.reply_timeout_s)"
                        )
                    chunk = port.readline()
                    line += chunk
            except GripperError:
                raise
            except _PORT_ERRORS as exc:
                self._drop()
                raise GripperError(f"gripper serial port {self.cfg.port} failed ({exc}); it will be reopened") from None
            return line.decode(errors="replace").strip()

    def _check(self, command: str, reply: str) -> str:
        cfg = self.cfg
        if reply.startswith(cfg.ok_prefix):
            return reply[len(cfg.ok_prefix) :].strip()
        if reply.startswith(cfg.error_prefix):
            raise GripperError(f"gripper refused {command.strip()!r}: {reply}")
        raise GripperError(
            f"gripper answered {command.strip()!r} with an unknown line {reply!r} "
            f"(expected {cfg.ok_prefix!r} or {cfg.error_prefix!r})"
        )

    # Async half.

    async def _run(self, command: str) -> str:
        reply = await asyncio.to_thread(self._transact, command)
        return self._check(command, reply)

    async def grab(self) -> GripperResult:
        reply = await self._run(self.cfg.grab_command)
        self.state = GripperState.GRABBED
        return GripperResult(self.state, reply, self.cfg.magnetise_s)

    async def release(self) -> GripperResult:
        reply = await self._run(self.cfg.release_command)
        self.state = GripperState.RELEASED
        return GripperResult(self.state, reply, self.cfg.release_s)

    async def status(self) -> GripperResult:
        reply = await self._run(self.cfg.status_command)
        word = reply.split()[0].lower() if reply else ""
        self.state = {"grabbed": GripperState.GRABBED, "released": GripperState.RELEASED}.get(
            word, GripperState.UNKNOWN
        )
        return GripperResult(self.state, reply, 0.0)

    async def close(self) -> None:
        await asyncio.to_thread(self._drop)


class MavlinkGripper:
    """MAV_CMD_DO_GRIPPER through MAVSDK's gripper plugin."""

    def __init__(self, cfg: GripperConfig, system: Any) -> None:
        from mavsdk.asyncio.plugins.gripper import GripperAsync

        self.cfg = cfg
        self._plugin = GripperAsync(system)
        self.state = GripperState.UNKNOWN

    async def _send(self, grab: bool) -> GripperResult:
        from mavsdk.plugins.gripper import GripperError as MavsdkGripperError

        confirmed = True
        try:
            await (self._plugin.grab if grab else self._plugin.release)(self.cfg.mavlink_instance)
            reply = "accepted"
        except MavsdkGripperError as exc:
            name = exc.result.name
            if name != "UNKNOWN":
                raise GripperError(
                    f"autopilot gripper {self.cfg.mavlink_instance} {('grab' if grab else 'release')}: {name}"
                ) from None
            # PX4 answers IN_PROGRESS first, which MAVSDK 4.1 reports as UNKNOWN: sent, not confirmed.
            reply, confirmed = "in progress (not confirmed)", False
        self.state = GripperState.GRABBED if grab else GripperState.RELEASED
        return GripperResult(self.state, reply, self.cfg.magnetise_s if grab else self.cfg.release_s, confirmed)

    async def grab(self) -> GripperResult:
        return await self._send(True)

    async def release(self) -> GripperResult:
        return await self._send(False)

    async def status(self) -> GripperResult:
        return GripperResult(self.state, "last command (MAVLink has no gripper state)", 0.0, confirmed=False)

    async def close(self) -> None:
        return None


class NoGripper:
    """``gripper.backend: none``: there is nothing to grab with."""

    async def _refuse(self) -> GripperResult:
        raise GripperError("no gripper is configured (gripper.backend: none)")

    async def grab(self) -> GripperResult:
        return await self._refuse()

    async def release(self) -> GripperResult:
        return await self._refuse()

    async def status(self) -> GripperResult:
        return GripperResult(GripperState.ABSENT, "no gripper configured", 0.0)

    async def close(self) -> None:
        return None


def open_gripper(cfg: GripperConfig, system: Any = None) -> Gripper:
    """The backend ``cfg.backend`` names (``system``: the MAVSDK system, for ``mavlink``)."""
    if cfg.backend == "serial":
        return SerialGripper(cfg)
    if cfg.backend == "mavlink":
        if system is None:
            raise GripperError("the mavlink gripper needs a connected vehicle")
        return MavlinkGripper(cfg, system)
    return NoGripper()
