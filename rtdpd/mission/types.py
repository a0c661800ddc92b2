"""The currency between the mission logic and everything else: samples in, set-points out."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Sample:
    """One telemetry sample: time (s, monotonic), position and velocity in local NED (m, m/s);
    where the link has them, the attitude (roll, pitch, yaw in rad, NED, nose up positive) and
    the autopilot's wind estimate (air velocity north, east in m/s): what wind learning reads.
    ``t_s`` is when the sample arrived (this computer's clock); ``autopilot_t_s`` is when PX4
    stamped it (its boot clock, LOCAL_POSITION_NED's ``time_boot_ms``) where the link has it,
    ``reset_counter`` PX4's estimator reset counter (ODOMETRY's), ``height_alt_m`` a second
    source of the height, any datum (ALTITUDE's ``altitude_amsl``)
    and ``estimator_flags`` ESTIMATOR_STATUS's flags: what the telemetry guard reads."""

    t_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    attitude_rad: tuple[float, float, float] | None = None
    wind_ne_mps: tuple[float, float] | None = None
    autopilot_t_s: float | None = None
    reset_counter: int | None = None
    height_alt_m: float | None = None
    estimator_flags: int | None = None


@dataclass(frozen=True)
class Setpoint:
    """A velocity set-point in local NED (m/s) with yaw (deg) and why it was chosen; with
    ``position_ned_m`` a position set-point whose velocity is the feed-forward (PX4's
    position + velocity OFFBOARD control)."""

    velocity_ned_mps: tuple[float, float, float]
    yaw_deg: float
    reason: str
    position_ned_m: tuple[float, float, float] | None = None
