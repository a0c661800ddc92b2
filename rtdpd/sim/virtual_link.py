"""The daemon's :class:`~rtdpd.io.vehicle_link.VehicleLink` over the test vehicle in this process.

No MAVSDK, no sockets: pymavlink message objects go through the vehicle's virtual port, and a
task on the loop steps the vehicle (:class:`rtdpd.sim.virtual_vehicle.VirtualVehicle`). On a
virtual-time loop (:mod:`rtdpd.sim.virtual_time`) a whole delivery takes a few seconds of wall
time. What is policy — the retry loop, may-we-Hold, the offboard-safety check, the verbs — is
:class:`rtdpd.io.link_policy.LinkPolicy`, the MAVSDK link's own; this module provides only the
primitives, speaking MAVLink as MAVSDK does:

* commands as COMMAND_LONG (PX4's modes by DO_SET_MODE, as MAVSDK's Action and Offboard send
  them), re-sent every 0.5 s without an ACK like MAVSDK's command sender; an ACK's result by
  MAVSDK's name (DENIED and TEMPORARILY_REJECTED are ``COMMAND_DENIED``, as MAVSDK reports both);
* parameters by PARAM_REQUEST_READ / PARAM_SET (PX4's integers bytewise in the float field);
* telemetry into the same :class:`~rtdpd.io.vehicle_cache.VehicleCache` (:mod:`.virtual_telemetry`);
* the set-point stream (:mod:`.virtual_stream`).

The gripper: the ``virtual`` backend works as anywhere; the ``mavlink`` backend goes through
MAVSDK's gripper plugin and needs the MAVSDK link (the vehicle's MAV_CMD_DO_GRIPPER is flown
by the end-to-end tests). The ground-station server needs MAVSDK too; the daemon's STATUSTEXT goes
to the vehicle as MAVSDK's (:mod:`.virtual_texts`), forwarded to a ground station on its GCS port.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import math
import struct
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

from rtdpd.config import LinkConfig
from rtdpd.errors import CommandFailed, LinkError, LinkTimeout
from rtdpd.io.discovery import Heard
from rtdpd.io.link_policy import LinkPolicy, ParamKind, VehicleAction
from rtdpd.io.realtime import SenderSettings
from rtdpd.io.vehicle_cache import VehicleCache
from rtdpd.logtypes import Log
from rtdpd.mission import Sample
from rtdpd.sim.virtual_stream import VirtualSetpointStream
from rtdpd.sim.virtual_telemetry import TelemetryDecoder
from rtdpd.sim.virtual_texts import VirtualTexts
from rtdpd.sim.virtual_vehicle import VirtualVehicle

#: MAVSDK's command sender: an unacknowledged COMMAND_LONG is sent again after this (s).
RESEND_S = 0.5

_CMD_ARM, _CMD_TAKEOFF, _CMD_LAND, _CMD_RTL, _CMD_SET_MODE, _CMD_INTERVAL = 400, 22, 21, 20, 176, 511
_MSG_LOCAL_POSITION_NED, _MSG_GLOBAL_POSITION_INT, _MSG_BATTERY_STATUS = 32, 33, 147
_RESULTS = {0: "SUCCESS", 1: "COMMAND_DENIED", 2: "COMMAND_DENIED", 3: "UNSUPPORTED", 4: "FAILED", 6: "CANCELLED"}
_IN_PROGRESS = 5
_CMD_REQUEST_MESSAGE, _MSG_AUTOPILOT_VERSION, _MAV_AUTOPILOT_PX4 = 512, 148, 12
_PARAM_INT32 = 6
_NAN7 = (math.nan,) * 7


@dataclass(frozen=True)
class _Named:
    name: str


#: MAV_TYPE -> MAVSDK's vehicle type name, for the multi-rotors the test vehicle flies
_MULTICOPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15})


@dataclass(frozen=True)
class VirtualSystem:
    """What the daemon reads of MAVSDK's System: the autopilot is there, and what it is (from its
    HEARTBEAT, as MAVSDK has it)."""

    system_id: int
    decoder: TelemetryDecoder

    def get_system_id(self) -> int:
        return self.system_id

    def has_autopilot(self) -> bool:
        return True

    def autopilot_type(self) -> _Named:
        return _Named("PX4" if self.decoder.autopilot == _MAV_AUTOPILOT_PX4 else "UNKNOWN")

    def vehicle_type(self) -> _Named:
        return _Named("MULTICOPTER" if self.decoder.mav_type in _MULTICOPTER_TYPES else "UNKNOWN")


@dataclass(frozen=True)
class FirmwareVersion:
    """MAVSDK's Info.Version, as far as rtdpd.io.vehicle_info reads it."""

    flight_sw_major: int
    flight_sw_minor: int
    flight_sw_patch: int
    flight_sw_git_hash: str


class VirtualInfo:
    """MAVSDK's Info plugin over the virtual port: AUTOPILOT_VERSION on request."""

    def __init__(self, link: VirtualLink) -> None:
        self._link = link

    async def get_version(self) -> FirmwareVersion:
        return await self._link.autopilot_version()


class VirtualLink(LinkPolicy):
    """See the module docstring. ``VirtualLink.factory(vv)`` is the daemon's ``link=``."""

    def __init__(self, cfg: LinkConfig, log: Log | None, vehicle: VirtualVehicle) -> None:
        super().__init__(cfg, log, VehicleCache(cfg.lost_after_s, self._on_sample))
        self.vehicle = vehicle
        self.decoder = TelemetryDecoder(self.cache)
        self.system: VirtualSystem | None = None
        self.system_id: int | None = None
        self.heard = Heard(cfg.url, cfg.system_id)
        # STATUSTEXT for the ground station, through the vehicle's forwarding as MAVSDK's
        self._texts = VirtualTexts(vehicle.deliver, lambda: self._connected and self.cache.snapshot().alive)
        self.texts = self._texts.sent  # what was sent, as (level, text)
        self.mavsdk: object | None = None  # no MAVSDK here (the ground-station server needs one)
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._nowait: dict[int, Callable[[str], None]] = {}
        self._params: dict[str, list[asyncio.Future[tuple[float, int]]]] = {}
        self._versions: list[asyncio.Future[FirmwareVersion]] = []
        self._connected = False

    @classmethod
    def factory(cls, vehicle: VirtualVehicle) -> Callable[[LinkConfig, Log], VirtualLink]:
        """The daemon's ``link=`` for ``vehicle``."""
        return lambda cfg, log: cls(cfg, log, vehicle)

    # ------------------------------------------------------------------ receiving

    def _receive(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.vehicle.system_id:
            return
        kind = msg.get_type()
        if kind == "COMMAND_ACK":
            self._ack(int(msg.command), int(msg.result))
        elif kind == "AUTOPILOT_VERSION":
            version = _version(msg)
            for asked in self._versions:
                if not asked.done():
                    asked.set_result(version)
            self._versions.clear()
        elif kind == "PARAM_VALUE":
            for waiting in self._params.pop(str(msg.param_id), []):
                if not waiting.done():
                    waiting.set_result((float(msg.param_value), int(msg.param_type)))
        else:
            self.decoder.feed(msg)

    def _ack(self, command: int, result: int) -> None:
        if result == _IN_PROGRESS:
            return  # MAVSDK waits on for the final answer
        future = self._acks.pop(command, None)
        if future is not None and not future.done():
            future.set_result(result)
        on_result = self._nowait.pop(command, None)
        if on_result is not None:
            on_result(_RESULTS.get(result, "UNKNOWN"))

    def _on_sample(self) -> None:
        if self._sample_event is not None:
            self._sample_event.set()

    @property
    def sample(self) -> Sample | None:
        return self.cache.snapshot().sample

    # ------------------------------------------------------------------ primitives

    def _send(self, msg: Any) -> None:
        if not self._connected:
            raise LinkError("not connected to the autopilot")
        self.vehicle.deliver(msg)

    def _command_long(self, command: int, params: tuple[float, ...]) -> Any:
        full = (*params, *_NAN7)[:7] if len(params) < 7 else params
        return self.vehicle.port.client.command_long_encode(self.vehicle.system_id, 1, command, 0, *full)

    async def _command(self, command: int, params: tuple[float, ...], *, what: str, timeout_s: float) -> None:
        """One COMMAND_LONG, re-sent every RESEND_S until acknowledged or ``timeout_s``."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[int] = loop.create_future()
        self._acks[command] = future
        msg = self._command_long(command, params)
        deadline = loop.time() + timeout_s
        try:
            while True:
                self._send(msg)
                left = deadline - loop.time()
                if left <= 0.0:
                    raise LinkTimeout(f"{what}: no answer from the vehicle within {timeout_s:g} s")
                try:
                    result = await asyncio.wait_for(asyncio.shield(future), min(RESEND_S, left))
                    break
                except TimeoutError:
                    continue
        finally:
            if self._acks.get(command) is future:
                del self._acks[command]
        if result != 0:
            raise CommandFailed(what, _RESULTS.get(result, "UNKNOWN"))

    def _action_message(self, action: VehicleAction) -> tuple[int, tuple[float, ...]]:
        name = action.name
        if name == "arm":
            return _CMD_ARM, (1.0, 0.0)
        if name == "takeoff":
            return _CMD_TAKEOFF, _NAN7
        if name == "hold":
            return _CMD_SET_MODE, (1.0, 4.0, 3.0)  # custom, AUTO, LOITER
        if name == "land":
            return _CMD_LAND, (0.0, 0.0, 0.0, *_NAN7[:4])
        if name == "return_to_launch":
            return _CMD_RTL, ()
        if name == "offboard_start":
            return _CMD_SET_MODE, (1.0, 6.0, 0.0)  # custom, OFFBOARD
        raise LinkError(f"the virtual link cannot send {name}")

    async def send_action(self, action: VehicleAction, *, what: str, timeout_s: float) -> None:
        if action.name == "set_takeoff_altitude":
            if action.value is None:
                raise LinkError(f"{what}: no altitude given")
            await self._set_param("MIS_TAKEOFF_ALT", float(action.value), what=what, timeout_s=timeout_s)
            return
        if action.name == "offboard_start":
            stream = action.stream
            if not isinstance(stream, VirtualSetpointStream):
                raise LinkError("offboard start: the stream is not this link's")
            if stream.sent == 0:
                raise CommandFailed(what, "NO_SETPOINT_SET")  # MAVSDK's own check
        command, params = self._action_message(action)
        await self._command(command, params, what=what, timeout_s=timeout_s)

    def send_action_nowait(self, action: VehicleAction, on_result: Callable[[str], None] | None) -> bool:
        if not self._connected:
            return False
        command, params = self._action_message(action)
        if on_result is not None:
            self._nowait[command] = on_result
        self._send(self._command_long(command, params))
        return True

    async def _param_value(self, name: str, request: Any, *, what: str, timeout_s: float) -> tuple[float, int]:
        loop = asyncio.get_running_loop()
        future: asyncio.Future[tuple[float, int]] = loop.create_future()
        self._params.setdefault(name, []).append(future)
        deadline = loop.time() + timeout_s
        try:
            while True:
                self._send(request)
                left = deadline - loop.time()
                if left <= 0.0:
                    raise LinkTimeout(f"{what}: no answer from the vehicle within {timeout_s:g} s")
                try:
                    return await asyncio.wait_for(asyncio.shield(future), min(RESEND_S, left))
                except TimeoutError:
                    continue
        finally:
            waiting = self._params.get(name, [])
            if future in waiting:
                waiting.remove(future)

    async def read_param(self, name: str, kind: ParamKind, *, timeout_s: float) -> float | int:
        mav = self.vehicle.port.client
        request = mav.param_request_read_encode(self.vehicle.system_id, 1, name.encode(), -1)
        value, wire_type = await self._param_value(name, request, what=f"reading PX4 parameter {name}",
                                                   timeout_s=timeout_s)  # fmt: skip
        if wire_type == _PARAM_INT32:
            as_int: int = struct.unpack("<i", struct.pack("<f", value))[0]
            return as_int if kind == "int" else float(as_int)
        return int(value) if kind == "int" else value

    async def _set_param(self, name: str, value: float, *, what: str, timeout_s: float) -> None:
        mav = self.vehicle.port.client
        request = mav.param_set_encode(self.vehicle.system_id, 1, name.encode(), value, 9)  # REAL32
        await self._param_value(name, request, what=what, timeout_s=timeout_s)

    def open_stream(self, sender: SenderSettings | None = None) -> VirtualSetpointStream:
        if not self._connected:
            raise LinkError("not connected to the autopilot")
        return VirtualSetpointStream(self._send, self.vehicle.port.client, self.vehicle.system_id, sender)

    # ------------------------------------------------------------------ connection

    async def connect(self) -> None:
        """Listen to the vehicle until its first heartbeat (``link.connect_timeout_s``)."""
        self._sample_event = asyncio.Event()
        self.vehicle.listen(self._receive)
        self.vehicle.start()
        self._connected = True
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.connect_timeout_s
        while not math.isfinite(self.cache.snapshot().mode_t_s):
            if loop.time() > deadline:
                raise LinkError(f"no autopilot answered on {self.cfg.url} within {self.cfg.connect_timeout_s:g} s")
            await self.pause(0.1)
        self.system_id = self.vehicle.system_id
        self.heard.add(self.system_id, True)
        self.system = VirtualSystem(self.system_id, self.decoder)
        self.log("link.autopilot", system_id=self.system_id, link_system_id=self.cfg.system_id or "auto",
                 systems=self.heard.named())  # fmt: skip

    async def wait_healthy(self, timeout_s: float, on_wait: Callable[[str], None] | None = None) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        why = f"no health report from autopilot system id {self.system_id} yet"
        while loop.time() < deadline:
            h = self.decoder.health
            checks = {
                "local position": h.is_local_position_ok,
                "global position": h.is_global_position_ok,
                "home position": h.is_home_position_ok,
                "armable": h.is_armable,
            }
            failing = [name for name, ok in checks.items() if not ok]
            if not failing:
                return
            why = f"autopilot system id {self.system_id}: " + ", ".join(failing) + " not OK"
            if on_wait is not None:
                on_wait(why)
            await self.pause(0.2)
        raise LinkError(f"the vehicle is not ready after {timeout_s:g} s: {why} (link.health_timeout_s)")

    async def set_rates(self, rate_hz: float) -> None:
        for msg_id in (_MSG_LOCAL_POSITION_NED, _MSG_GLOBAL_POSITION_INT):
            with contextlib.suppress(LinkError):  # a vehicle that refuses keeps its default rate
                await self.set_message_rate(msg_id, rate_hz, "setting a telemetry rate")

    async def settle_discovery(self) -> None:
        """One vehicle in this process: nothing more to hear."""

    async def watch_systems(self) -> None:
        """No other system can appear on a virtual port."""

    def check_systems(self) -> None:
        """One autopilot on a virtual port: the same check as MAVSDK's link, on what was heard."""
        self.heard.check()

    def vanished_port(self) -> str | None:
        return None  # no device to vanish

    async def reopen_serial(self) -> None:
        return None

    async def watch_autopilot_clock(self, on_boot_s: Callable[[float], None]) -> None:
        self.decoder.on_boot_s.append(on_boot_s)

    def status_text(self, text: str, level: str = "info") -> None:
        self._texts.post(text, level)

    async def call(self, fn: Callable[..., object], *args: object, what: str, timeout_s: float | None = None) -> object:
        """What rtdpd.io.vehicle_info asks of MAVSDK: its Info plugin (served here over the port,
        AUTOPILOT_VERSION on request) and that plugin's calls. No other MAVSDK call exists here."""
        if getattr(fn, "__module__", "").startswith("mavsdk.plugins.info") and getattr(fn, "__name__", "") == "Info":
            return VirtualInfo(self)
        if getattr(fn, "__self__", None).__class__ is VirtualInfo:
            result = fn(*args)
            if inspect.isawaitable(result):
                bound = self.cfg.call_timeout_s if timeout_s is None else timeout_s
                try:
                    async with asyncio.timeout(bound):
                        return await result
                except TimeoutError:
                    raise LinkTimeout(f"{what}: no answer from the vehicle within {bound:g} s") from None
            return result
        raise LinkError(f"{what}: not on a virtual link (no MAVSDK)")

    async def autopilot_version(self) -> FirmwareVersion:
        """AUTOPILOT_VERSION, asked for by MAV_CMD_REQUEST_MESSAGE (as MAVSDK's Info does)."""
        future: asyncio.Future[FirmwareVersion] = asyncio.get_running_loop().create_future()
        self._versions.append(future)
        await self._command(_CMD_REQUEST_MESSAGE, (float(_MSG_AUTOPILOT_VERSION),), what="requesting AUTOPILOT_VERSION",
                            timeout_s=self.cfg.call_timeout_s)  # fmt: skip
        return await future

    def battery_source(self) -> VirtualBatterySource:
        return VirtualBatterySource(self)

    async def set_message_rate(self, msg_id: int, rate_hz: float, what: str) -> None:
        """SET_MESSAGE_INTERVAL, as MAVSDK's set_rate_* calls send it; raises LinkError if refused."""
        await self._command(_CMD_INTERVAL, (float(msg_id), 1e6 / rate_hz, *_NAN7[:5]), what=what,
                            timeout_s=self.cfg.call_timeout_s)  # fmt: skip

    async def close(self) -> None:
        self._connected = False
        self.vehicle.unlisten(self._receive)
        for future in self._acks.values():
            future.cancel()
        self._acks.clear()


def _version(msg: Any) -> FirmwareVersion:
    sw = int(msg.flight_sw_version)
    custom = bytes(int(b) & 0xFF for b in msg.flight_custom_version)
    return FirmwareVersion((sw >> 24) & 0xFF, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF, custom.hex())


class VirtualBatterySource:
    """BATTERY_STATUS for the ``mavlink`` power backend: what MAVSDK's battery telemetry gives."""

    def __init__(self, link: VirtualLink) -> None:
        self._link = link
        self._decoder = link.decoder

    async def set_rate_battery(self, rate_hz: float) -> None:
        await self._link.set_message_rate(_MSG_BATTERY_STATUS, rate_hz, "setting the battery telemetry rate")

    async def subscribe_battery(self) -> AsyncIterator[Any]:
        queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=100)

        def on_battery(b: object) -> None:
            if queue.full():
                queue.get_nowait()
            queue.put_nowait(b)

        self._decoder.on_battery.append(on_battery)
        try:
            while True:
                yield await queue.get()
        finally:
            with contextlib.suppress(ValueError):
                self._decoder.on_battery.remove(on_battery)
