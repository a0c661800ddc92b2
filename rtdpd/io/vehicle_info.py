"""Which vehicle answered: PX4's firmware version (AUTOPILOT_VERSION, through MAVSDK's info
plugin) and the autopilot and vehicle type of its HEARTBEAT, for the journal's start-up line.

Every call is bounded: AUTOPILOT_VERSION may come a moment after the first heartbeat (MAVSDK
asks for it when it discovers the system), so the version is asked again until ``timeout_s``.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

from rtdpd import clock

#: How often the version is asked again while MAVSDK has not received it yet.
RETRY_S = 0.5


@dataclass(frozen=True)
class VehicleInfo:
    firmware: str | None  # "v1.15.4" (None: not received)
    autopilot: str | None  # "PX4", "ARDUPILOT", ...
    vehicle: str | None  # "MULTICOPTER", ...
    error: str | None = None  # why the version is unknown

    def to_json(self) -> dict[str, Any]:
        return {"firmware": self.firmware, "autopilot": self.autopilot, "vehicle": self.vehicle, "error": self.error}


def firmware_text(version: Any) -> str:
    """``v1.15.4`` from MAVSDK's Version (with ``-<hash>`` when PX4 sends its git hash)."""
    text = f"v{version.flight_sw_major}.{version.flight_sw_minor}.{version.flight_sw_patch}"
    git = str(getattr(version, "flight_sw_git_hash", "") or "").strip("\x00 ")
    return f"{text} ({git[:8]})" if git and set(git) != {"0"} else text


def _enum_name(fn: Any) -> str | None:
    try:
        value = fn()
    except Exception:
        return None
    name = getattr(value, "name", None)
    return str(name) if name else None


class VehicleInfoReader:
    """Reads :class:`VehicleInfo` over ``link`` (a connected :class:`~rtdpd.io.link.MavsdkLink`).

    Its MAVSDK info plugin lives as long as the reader (the daemon's): were it collected while
    the link tears MAVSDK down, both would release it (a heap corruption, seen as an abort).
    """

    def __init__(self, link: Any) -> None:
        self.link = link
        self.plugin: Any = None

    async def read(self, timeout_s: float = 5.0) -> VehicleInfo:
        """The firmware version and the vehicle's types; unknown parts None, with the reason.
        MAVSDK says GENERIC until it has processed the autopilot's HEARTBEAT: asked again too."""
        link = self.link
        deadline = clock.now() + timeout_s
        firmware: str | None = None
        error = "no answer"
        while True:
            left = deadline - clock.now()
            autopilot, vehicle = _types(link.system)
            if firmware is None:
                try:
                    firmware = await self._version(max(0.1, min(left, 2.0)))
                except Exception as exc:
                    error = str(exc) or type(exc).__name__
            if firmware is not None and autopilot not in _NOT_YET and vehicle not in _NOT_YET:
                return VehicleInfo(firmware, autopilot, vehicle)
            if clock.now() + RETRY_S > deadline:
                return VehicleInfo(firmware, autopilot, vehicle, error=None if firmware else error)
            await asyncio.sleep(RETRY_S)

    async def _version(self, timeout_s: float) -> str:
        if self.plugin is None:
            from mavsdk.plugins.info import Info

            self.plugin = await self.link.call(Info, self.link.system, what="opening MAVSDK's info plugin")
        version = await self.link.call(self.plugin.get_version, what="reading PX4's firmware version",
                                       timeout_s=timeout_s)  # fmt: skip
        return firmware_text(version)


#: MAVSDK's types before it has processed a HEARTBEAT of the autopilot.
_NOT_YET = (None, "UNKNOWN", "GENERIC")


def _types(system: Any) -> tuple[str | None, str | None]:
    autopilot = _enum_name(system.autopilot_type) if hasattr(system, "autopilot_type") else None
    vehicle = _enum_name(system.vehicle_type) if hasattr(system, "vehicle_type") else None
    return autopilot, vehicle
