"""PX4's MAVLink telemetry read the way MAVSDK reads it, into the link's :class:`VehicleCache`.

The virtual link receives the test vehicle's pymavlink message objects (no wire, no MAVSDK);
this turns them into what MAVSDK's telemetry plugin would have delivered: the flight mode by
MAVSDK's name (``HOLD`` for PX4's AUTO_LOITER, ``RETURN_TO_LAUNCH`` for AUTO_RTL), armed and
in-air, stamped local positions with PX4's estimator reports, the global position, the battery,
the attitude and PX4's wind estimate; and the health MAVSDK derives from SYS_STATUS and
HOME_POSITION. The cache, its snapshots and the may-we-command policy are the MAVSDK link's own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from rtdpd.io import stamps
from rtdpd.io.vehicle_cache import VehicleCache

# PX4's custom mode (commander/px4_custom_mode.h) as (main, sub) -> MAVSDK's FlightMode name.
_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RETURN_TO_LAUNCH", 6: "LAND", 8: "FOLLOW_ME"}

_MODE_FLAG_CUSTOM, _MODE_FLAG_ARMED = 1, 128
_SENSOR_GPS, _SENSOR_AHRS, _PREARM_CHECK = 32, 1 << 21, 1 << 28
_LANDED_IN_AIR, _LANDED_TAKEOFF, _LANDED_LANDING, _LANDED_ON_GROUND = 2, 3, 4, 1


class Message(Protocol):
    """What the decoder needs of a pymavlink message object."""

    def get_type(self) -> str: ...

    def to_dict(self) -> dict[str, object]: ...


def flight_mode_name(base_mode: int, custom_mode: int) -> str:
    """MAVSDK's FlightMode name for a PX4 HEARTBEAT's modes (UNKNOWN for modes it has none for)."""
    if not base_mode & _MODE_FLAG_CUSTOM:
        return "UNKNOWN"
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        return _AUTO_SUB_MODES.get(sub, "UNKNOWN")
    return _MAIN_MODES.get(main, "UNKNOWN")


@dataclass(frozen=True)
class Health:
    """MAVSDK's Telemetry.Health, as far as the daemon reads it."""

    is_local_position_ok: bool = False
    is_global_position_ok: bool = False
    is_home_position_ok: bool = False
    is_armable: bool = False


@dataclass(frozen=True)
class _Mode:
    name: str


@dataclass(frozen=True)
class _Position:
    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float


@dataclass(frozen=True)
class _Battery:
    remaining_percent: float
    voltage_v: float
    current_battery_a: float


@dataclass(frozen=True)
class _Euler:
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True)
class _Wind:
    wind_x_ned_m_s: float
    wind_y_ned_m_s: float


def _f(d: dict[str, object], key: str) -> float:
    value = d.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def _i(d: dict[str, object], key: str) -> int:
    value = d.get(key)
    return int(value) if isinstance(value, int) else 0


class TelemetryDecoder:
    """Feeds ``cache`` from the vehicle's messages; keeps health and the autopilot's clock."""

    def __init__(self, cache: VehicleCache) -> None:
        self.cache = cache
        self.health = Health()
        self.on_boot_s: list[Callable[[float], None]] = []  # watch_autopilot_clock's observers
        self.on_battery: list[Callable[[object], None]] = []  # the mavlink power backend's readings
        self._home = False
        self.autopilot: int | None = None  # the HEARTBEAT's MAV_AUTOPILOT and MAV_TYPE
        self.mav_type: int | None = None
        self._handlers: dict[str, Callable[[dict[str, object]], None]] = {
            "HEARTBEAT": self._heartbeat,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "BATTERY_STATUS": self._battery,
            "ATTITUDE": self._attitude,
            "WIND_COV": self._wind,
            "SYS_STATUS": self._sys_status,
            "HOME_POSITION": self._home_position,
        }

    def feed(self, msg: Message) -> None:
        name = msg.get_type()
        handler = self._handlers.get(name)
        if handler is not None:
            handler(msg.to_dict())
        elif name in ("ODOMETRY", "ALTITUDE", "ESTIMATOR_STATUS"):
            self.cache.reports.on_message(name, msg.to_dict())

    def _heartbeat(self, d: dict[str, object]) -> None:
        self.autopilot, self.mav_type = _i(d, "autopilot"), _i(d, "type")
        base = _i(d, "base_mode")
        self.cache.armed(bool(base & _MODE_FLAG_ARMED))
        self.cache.flight_mode(_Mode(flight_mode_name(base, _i(d, "custom_mode"))))

    def _extended_sys_state(self, d: dict[str, object]) -> None:
        landed = _i(d, "landed_state")
        if landed in (_LANDED_IN_AIR, _LANDED_TAKEOFF, _LANDED_LANDING):
            self.cache.in_air(True)
        elif landed == _LANDED_ON_GROUND:
            self.cache.in_air(False)

    def _local_position(self, d: dict[str, object]) -> None:
        lp = stamps.local_position(d)
        if lp is not None:
            self.cache.local_position(lp)

    def _global_position(self, d: dict[str, object]) -> None:
        lat, lon = _i(d, "lat"), _i(d, "lon")
        unknown = lat == 0x7FFFFFFF or lon == 0x7FFFFFFF
        self.cache.position(
            _Position(
                math.nan if unknown else lat * 1e-7,
                math.nan if unknown else lon * 1e-7,
                _f(d, "relative_alt") * 1e-3,
            )
        )

    def _battery(self, d: dict[str, object]) -> None:
        cells = d.get("voltages")
        mv = [c for c in cells if isinstance(c, int) and c != 65535] if isinstance(cells, list) else []
        current = _f(d, "current_battery")
        remaining = _f(d, "battery_remaining")
        battery = _Battery(
            remaining if remaining >= 0 else math.nan,
            sum(mv) * 1e-3 if mv else math.nan,
            current * 1e-2 if current >= 0 else math.nan,
        )
        self.cache.battery(battery)
        for observe in self.on_battery:
            observe(battery)

    def _attitude(self, d: dict[str, object]) -> None:
        roll, pitch, yaw = (math.degrees(_f(d, k)) for k in ("roll", "pitch", "yaw"))
        self.cache.attitude_euler(_Euler(roll, pitch, yaw))
        boot_s = _f(d, "time_boot_ms") * 1e-3
        for observe in self.on_boot_s:
            observe(boot_s)

    def _wind(self, d: dict[str, object]) -> None:
        self.cache.wind(_Wind(_f(d, "wind_x"), _f(d, "wind_y")))

    def _sys_status(self, d: dict[str, object]) -> None:
        health = _i(d, "onboard_control_sensors_health")
        located = bool(health & _SENSOR_GPS) and bool(health & _SENSOR_AHRS)
        self.health = Health(located, located, self._home, bool(health & _PREARM_CHECK))

    def _home_position(self, d: dict[str, object]) -> None:
        self._home = True
        h = self.health
        self.health = Health(h.is_local_position_ok, h.is_global_position_ok, True, h.is_armable)
