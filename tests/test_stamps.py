"""PX4's stamps and estimator reports from MavlinkDirect's JSON, into the link's samples."""

from __future__ import annotations

import json
import math

from rtdpd.io import stamps
from rtdpd.io.link import VehicleCache


def test_local_position_needs_its_stamp_and_keeps_nan() -> None:
    f = stamps.fields(json.dumps({"time_boot_ms": 1500, "x": 1.0, "y": 2.0, "z": None, "vx": 0.5, "vy": 0, "vz": 0}))
    assert f is not None
    lp = stamps.local_position(f)
    assert lp is not None and lp[0] == 1.5 and lp[1][:2] == (1.0, 2.0) and math.isnan(lp[1][2])
    assert stamps.local_position({"time_boot_ms": 0, "x": 1.0}) is None
    assert stamps.fields("not json") is None and stamps.fields("[1, 2]") is None


def test_reports_are_attached_to_the_next_sample_while_fresh() -> None:
    cache = VehicleCache(1.5)
    r = cache.reports
    r.on_message("ODOMETRY", {"time_usec": 1_000_000, "reset_counter": 3})
    r.on_message("ALTITUDE", {"time_usec": 1_000_000, "altitude_amsl": 10.0})
    r.on_message("ESTIMATOR_STATUS", {"time_usec": 1_000_000, "flags": 831})
    cache.local_position((1.2, (0.0, 0.0, -10.0), (0.0, 0.0, -2.0)))  # climbing 2 m/s
    s = cache.snapshot().sample
    assert s is not None and s.autopilot_t_s == 1.2 and s.reset_counter == 3 and s.estimator_flags == 831
    assert s.height_alt_m is not None and abs(s.height_alt_m - 10.4) < 1e-9  # carried forward 0.2 s
    cache.local_position((5.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))  # ALTITUDE 4 s old, flags 4 s old
    s = cache.snapshot().sample
    assert s is not None and s.height_alt_m is None and s.estimator_flags is None and s.reset_counter == 3


def test_mavsdk_position_velocity_fallback_has_no_stamp() -> None:
    class V:
        north_m, east_m, down_m = 1.0, 2.0, -3.0
        north_m_s, east_m_s, down_m_s = 0.1, 0.2, 0.3

    class PV:
        position = velocity = V()

    cache = VehicleCache(1.5)
    cache.position_velocity(PV())
    s = cache.snapshot().sample
    assert s is not None and s.autopilot_t_s is None and s.position_ned_m == (1.0, 2.0, -3.0)
