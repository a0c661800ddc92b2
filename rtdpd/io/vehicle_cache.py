"""The vehicle as last reported: one cache for every link, MAVSDK's or the virtual one.

A link's receive side (MAVSDK's callback threads, or the simulator's message pump) writes the
newest telemetry into a :class:`VehicleCache`; the event loop and the watchdog read consistent
:class:`VehicleSnapshot` objects, so a stuck event loop cannot make the watchdog blind. The
cache's feeders take MAVSDK's telemetry types by shape (the protocols below), so any link can
feed it with objects that have those fields. Time is :func:`rtdpd.clock.now`.

The link is judged by the age of telemetry, not a heartbeat flag that flaps under packet loss,
and the flight mode is trusted only when fresh: reported by a heartbeat received since telemetry
last resumed after an outage (a Hold commanded on a stale belief would cancel the Land or
Return PX4 began while the link was down).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

from rtdpd import clock
from rtdpd.io import stamps
from rtdpd.mission import Sample

#: Oldest attitude attached to a position sample (s): older says nothing of this sample's tilt.
ATTITUDE_FRESH_S = 0.2
#: Oldest autopilot wind estimate attached (s): PX4 sends WIND_COV at a few Hz, and wind is slow.
WIND_FRESH_S = 3.0


# --------------------------------------------------------------------------- what the feeders read


class NedPosition(Protocol):
    @property
    def north_m(self) -> float: ...
    @property
    def east_m(self) -> float: ...
    @property
    def down_m(self) -> float: ...


class NedVelocity(Protocol):
    @property
    def north_m_s(self) -> float: ...
    @property
    def east_m_s(self) -> float: ...
    @property
    def down_m_s(self) -> float: ...


class PositionVelocity(Protocol):
    """MAVSDK's ``PositionVelocityNed``."""

    @property
    def position(self) -> NedPosition: ...
    @property
    def velocity(self) -> NedVelocity: ...


class Euler(Protocol):
    """MAVSDK's ``EulerAngle`` (degrees)."""

    @property
    def roll_deg(self) -> float: ...
    @property
    def pitch_deg(self) -> float: ...
    @property
    def yaw_deg(self) -> float: ...


class Wind(Protocol):
    """MAVSDK's ``Wind`` (PX4's WIND_COV)."""

    @property
    def wind_x_ned_m_s(self) -> float: ...
    @property
    def wind_y_ned_m_s(self) -> float: ...


class GlobalPosition(Protocol):
    """MAVSDK's ``Position``."""

    @property
    def relative_altitude_m(self) -> float: ...
    @property
    def latitude_deg(self) -> float: ...
    @property
    def longitude_deg(self) -> float: ...


class Battery(Protocol):
    """MAVSDK's ``Battery`` (``current_battery_a`` is read when present)."""

    @property
    def remaining_percent(self) -> float | None: ...
    @property
    def voltage_v(self) -> float | None: ...


# --------------------------------------------------------------------------- the snapshot


@dataclass(frozen=True)
class VehicleSnapshot:
    """The vehicle as last reported, read at ``now_s`` (monotonic)."""

    now_s: float
    lost_after_s: float
    sample: Sample | None = None
    flight_mode: str = "UNKNOWN"
    mode_t_s: float = -math.inf  # when a heartbeat last reported the mode
    regained_t_s: float = -math.inf  # when telemetry last resumed after an outage
    outage_t_s: float = -math.inf  # an outage known for certain (a vanished port) began; nothing before counts
    armed: bool = False
    in_air: bool = False
    relative_altitude_m: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    battery_pct: float | None = None
    battery_v: float | None = None
    battery_a: float | None = None  # PX4's own current (None: PX4 reports none, -1)
    battery_t_s: float | None = None  # when that BATTERY_STATUS arrived (monotonic)

    @property
    def telemetry_age_s(self) -> float:
        return math.inf if self.sample is None else self.now_s - self.sample.t_s

    @property
    def alive(self) -> bool:
        """Telemetry is arriving (the only honest test of a link under packet loss)."""
        fresh = self.sample is not None and self.sample.t_s > self.outage_t_s
        return fresh and self.telemetry_age_s <= self.lost_after_s

    @property
    def mode_trusted(self) -> bool:
        """The mode comes from a heartbeat received since the link last came back."""
        return self.alive and self.mode_t_s >= self.regained_t_s and math.isfinite(self.mode_t_s)

    def in_mode(self, *names: str) -> bool:
        return self.mode_trusted and self.flight_mode in names

    def reports(self, name: str, since_s: float) -> bool:
        """A heartbeat received after ``since_s`` (a command's start) says ``name``: the cached
        mode from before the command proves nothing (at 50 % loss heartbeats go missing for
        seconds)."""
        return self.mode_trusted and self.mode_t_s > since_s and self.flight_mode == name

    def in_ours(self, switched_s: float | None, ours: tuple[str, ...] = ("OFFBOARD",),
                switched_to: str = "OFFBOARD") -> str | None:  # fmt: skip
        """The mode PX4 is freshly known to be in, or None when no fresh heartbeat tells it.

        ``switched_s``: when PX4 acknowledged our switch to ``switched_to``; a heartbeat heard
        before then reports the mode PX4 has left, so ``switched_to`` is believed instead."""
        if not self.mode_trusted:
            return None
        if switched_s is not None and self.mode_t_s <= switched_s:
            return switched_to
        return self.flight_mode


# --------------------------------------------------------------------------- the cache


class VehicleCache:
    """Newest telemetry, written by the link's receive threads, read by anyone."""

    def __init__(self, lost_after_s: float, on_sample: Callable[[], None] | None = None) -> None:
        self._lock = threading.Lock()
        self._snap = VehicleSnapshot(0.0, lost_after_s)
        self._on_sample = on_sample
        self.samples = 0
        self._attitude: tuple[float, tuple[float, float, float]] | None = None  # (when, roll/pitch/yaw rad)
        self._wind: tuple[float, tuple[float, float]] | None = None  # (when, air velocity N/E m/s)
        self.reports = stamps.EstimatorReports()  # PX4's reset counter, global altitude, estimator flags

    def snapshot(self, now_s: float | None = None) -> VehicleSnapshot:
        with self._lock:
            snap = self._snap
        return replace(snap, now_s=clock.now() if now_s is None else now_s)

    def _update(self, change: Callable[[VehicleSnapshot], VehicleSnapshot]) -> None:
        with self._lock:
            self._snap = change(self._snap)

    def position_velocity(self, pv: PositionVelocity) -> None:
        p, v = pv.position, pv.velocity
        self._store((p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s), None)

    def local_position(self, lp: stamps.LocalPosition) -> None:
        """LOCAL_POSITION_NED with PX4's stamp (MavlinkDirect), and PX4's estimator reports with it."""
        boot_s, pos, vel = lp
        self._store(pos, vel, boot_s)

    def _store(self, pos: tuple[float, float, float], vel: tuple[float, float, float], boot_s: float | None) -> None:
        now = clock.now()
        att = self._attitude
        attitude = att[1] if att is not None and now - att[0] <= ATTITUDE_FRESH_S else None
        w = self._wind
        wind = w[1] if w is not None and now - w[0] <= WIND_FRESH_S else None
        sample = Sample(now, pos, vel, attitude, wind)
        if boot_s is not None:
            r = self.reports
            sample = replace(sample, autopilot_t_s=boot_s, reset_counter=r.reset_counter,
                             height_alt_m=r.height_at(boot_s, vel[2]), estimator_flags=r.flags_at(boot_s))  # fmt: skip
        with self._lock:
            old = self._snap
            regained = old.sample is not None and (
                now - old.sample.t_s > old.lost_after_s or old.sample.t_s <= old.outage_t_s
            )  # an outage ended: modes heard before it are stale
            self._snap = replace(old, sample=sample, regained_t_s=now if regained else old.regained_t_s)
            self.samples += 1
        if self._on_sample is not None:
            self._on_sample()

    def outage(self) -> None:
        """The link is known to be cut (its serial device vanished): what was heard before
        proves nothing, so the link is lost until new telemetry comes, and the flight mode
        untrusted until a heartbeat after that — however young the last sample is."""
        now = clock.now()
        self._update(lambda s: replace(s, outage_t_s=now))

    def attitude_euler(self, e: Euler) -> None:
        """The newest attitude, attached to the next position sample (wind learning reads it)."""
        self._attitude = (
            clock.now(),
            (math.radians(e.roll_deg), math.radians(e.pitch_deg), math.radians(e.yaw_deg)),
        )

    def wind(self, w: Wind) -> None:
        """PX4's wind estimate (WIND_COV; sent only while its EKF2 estimates the wind)."""
        x, y = float(w.wind_x_ned_m_s), float(w.wind_y_ned_m_s)
        if math.isfinite(x) and math.isfinite(y):
            self._wind = (clock.now(), (x, y))

    def flight_mode(self, mode: object) -> None:
        """A heartbeat's mode: an enum member (its ``name``, e.g. ``OFFBOARD``) or a string."""
        name, now = str(getattr(mode, "name", mode)), clock.now()
        self._update(lambda s: replace(s, flight_mode=name, mode_t_s=now))

    def armed(self, value: object) -> None:
        armed = bool(value)
        self._update(lambda s: replace(s, armed=armed))

    def in_air(self, value: object) -> None:
        in_air = bool(value)
        self._update(lambda s: replace(s, in_air=in_air))

    def position(self, pos: GlobalPosition) -> None:
        alt, lat, lon = float(pos.relative_altitude_m), float(pos.latitude_deg), float(pos.longitude_deg)
        self._update(lambda s: replace(s, relative_altitude_m=alt, lat_deg=lat, lon_deg=lon))

    def battery(self, b: Battery) -> None:
        pct, volts = b.remaining_percent, b.voltage_v
        good_pct = float(pct) if pct is not None and math.isfinite(pct) and pct >= 0 else None
        good_v = float(volts) if volts is not None and math.isfinite(volts) and volts > 0 else None
        amps, now = _current(getattr(b, "current_battery_a", None)), clock.now()
        self._update(lambda s: replace(s, battery_pct=good_pct, battery_v=good_v, battery_a=amps, battery_t_s=now))


def _current(amps: object) -> float | None:
    """BATTERY_STATUS current: None where PX4 reports none (-1, NaN)."""
    if not isinstance(amps, (int, float)) or isinstance(amps, bool):
        return None
    return float(amps) if math.isfinite(amps) and amps >= 0 else None
