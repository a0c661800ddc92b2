"""The journal's "landed" and "disarmed" lines: PX4's in-air and armed flags watched for the
moment they fall, whoever brought the vehicle down (the mission's landing, PX4's failsafe, a
pilot). Pure: fed the flags of each tick, it returns the events to log.

The flags are believed only once PX4 has said them (``heard``): before the first telemetry
they are MAVSDK's defaults, and a daemon started on the ground must not log a landing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

Event = tuple[str, dict[str, Any]]


@dataclass
class GroundWatch:
    in_air: bool | None = None  # as last heard (None: not yet)
    armed: bool | None = None

    def observe(
        self, *, heard: bool, in_air: bool, armed: bool, flight_mode: str, state: str, log_path: str | None = None
    ) -> list[Event]:
        """The events of this tick: ``vehicle.landed`` when in-air falls and ``vehicle.disarmed``
        when armed falls (with the last flight log's path: where to look next), and
        ``vehicle.airborne`` / ``vehicle.armed`` when they rise, so the journal shows each flight's bounds."""
        if not heard:
            return []
        events: list[Event] = []
        common: dict[str, Any] = {"flight_mode": flight_mode, "state": state}
        down = {**common, "log_path": log_path}
        if self.in_air is not None and in_air != self.in_air:
            events.append(("vehicle.landed", down) if not in_air else ("vehicle.airborne", dict(common)))
        if self.armed is not None and armed != self.armed:
            events.append(("vehicle.disarmed", dict(down)) if not armed else ("vehicle.armed", dict(common)))
        self.in_air, self.armed = in_air, armed
        return events
