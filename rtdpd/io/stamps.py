"""PX4's own stamps and estimator reports, read from the raw MAVLink messages.

MAVSDK 4's telemetry plugin hands out LOCAL_POSITION_NED as ``PositionVelocityNed`` without its
``time_boot_ms``, and ODOMETRY without its ``reset_counter``; its MavlinkDirect plugin passes
any message on as JSON with every field. This module subscribes there to

* LOCAL_POSITION_NED — the position samples, stamped with PX4's ``time_boot_ms``;
* ODOMETRY — EKF2's ``reset_counter`` (PX4 v1.15 counts its position, velocity and attitude
  resets there; LOCAL_POSITION_NED has no counter);
* ALTITUDE — ``altitude_amsl`` (EKF2's global altitude), a second source for the height (only
  its changes are compared, so the datum does not matter; not ``altitude_relative``, which
  steps when a ground station moves home);
* ESTIMATOR_STATUS — EKF2's solution and fault ``flags``,

and keeps the newest of the last three for the next sample. Written from MAVSDK's threads;
each value is one tuple replaced whole.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable
from typing import Any

#: Oldest ALTITUDE attached to a sample (s of autopilot time); PX4 sends it at ~9 Hz.
ALTITUDE_FRESH_S = 0.5
#: Oldest ESTIMATOR_STATUS attached (s of autopilot time); PX4 sends it at ~1 Hz.
ESTIMATOR_FRESH_S = 3.0

LocalPosition = tuple[float, tuple[float, float, float], tuple[float, float, float]]  # (boot s, NED m, NED m/s)


def fields(fields_json: str) -> dict[str, Any] | None:
    """A MavlinkDirect message's fields (NaN arrives as null), or None if they do not parse."""
    try:
        out = json.loads(fields_json)
    except (ValueError, TypeError):
        return None
    return out if isinstance(out, dict) else None


def _num(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def local_position(f: dict[str, Any]) -> LocalPosition | None:
    """LOCAL_POSITION_NED as (PX4 boot time s, position, velocity); None without a stamp."""
    boot_ms = _num(f.get("time_boot_ms"))
    if not math.isfinite(boot_ms) or boot_ms <= 0:
        return None
    pos = (_num(f.get("x")), _num(f.get("y")), _num(f.get("z")))
    vel = (_num(f.get("vx")), _num(f.get("vy")), _num(f.get("vz")))
    return boot_ms / 1000.0, pos, vel


class EstimatorReports:
    """The newest reset counter, global altitude and estimator flags, for the next sample."""

    def __init__(self) -> None:
        self.reset_counter: int | None = None
        self._altitude: tuple[float, float] | None = None  # (boot s, altitude AMSL m)
        self._flags: tuple[float, int] | None = None  # (boot s, ESTIMATOR_STATUS flags)

    def on_message(self, name: str, f: dict[str, Any]) -> None:
        t = _num(f.get("time_usec")) * 1e-6
        if name == "ODOMETRY":
            counter = f.get("reset_counter")
            if isinstance(counter, int):
                self.reset_counter = counter
        elif name == "ALTITUDE":
            rel = _num(f.get("altitude_amsl"))
            if math.isfinite(rel) and math.isfinite(t):
                self._altitude = (t, rel)
        elif name == "ESTIMATOR_STATUS":
            flags = f.get("flags")
            if isinstance(flags, int) and math.isfinite(t):
                self._flags = (t, flags)

    def height_at(self, boot_s: float, v_down_mps: float) -> float | None:
        """PX4's altitude carried forward to ``boot_s`` with the sample's own climb rate."""
        alt = self._altitude
        if alt is None or not math.isfinite(v_down_mps) or not 0.0 <= boot_s - alt[0] <= ALTITUDE_FRESH_S:
            return None
        return alt[1] - (boot_s - alt[0]) * v_down_mps

    def flags_at(self, boot_s: float) -> int | None:
        fl = self._flags
        if fl is None or not 0.0 <= boot_s - fl[0] <= ESTIMATOR_FRESH_S:
            return None
        return fl[1]


def subscribe(system: Any, on_local: Callable[[LocalPosition], None], reports: EstimatorReports) -> Callable[[], None]:
    """Subscribe through MavlinkDirect; returns the unsubscriber. Raises if the plugin is not there."""
    from mavsdk.plugins.mavlink_direct import MavlinkDirect

    plugin = MavlinkDirect(system)

    def on_lpn(msg: Any, _user_data: Any = None) -> None:
        f = fields(msg.fields_json)
        lp = local_position(f) if f is not None else None
        if lp is not None:
            on_local(lp)

    def on_report(msg: Any, _user_data: Any = None) -> None:
        f = fields(msg.fields_json)
        if f is not None:
            reports.on_message(msg.message_name, f)

    handles = [plugin.subscribe_message("LOCAL_POSITION_NED", on_lpn)]
    handles += [plugin.subscribe_message(n, on_report) for n in ("ODOMETRY", "ALTITUDE", "ESTIMATOR_STATUS")]

    def unsubscribe() -> None:
        for h in handles:
            with contextlib.suppress(Exception):
                plugin.unsubscribe_message(h)
        with contextlib.suppress(Exception):
            plugin.destroy()

    return unsubscribe
