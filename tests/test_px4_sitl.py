"""Opt-in: the same flight against a real PX4 SITL.

Run with a PX4 v1.15 SITL up and ``RTDPD_PX4_URL=udpin://0.0.0.0:14540 pytest -m px4_sitl``.
Skipped when the variable is not set (no PX4 build exists on our machines).
"""

from __future__ import annotations

import math
import os

import pytest
from mavsdk.asyncio.plugins.offboard import OffboardError
from mavsdk.asyncio.plugins.telemetry import FlightMode
from vehicle_flows import (
    arm_and_takeoff,
    connect,
    fly_north_and_hold,
    land_and_disarm,
    mode_is,
    start_offboard,
    wait_for,
    wait_healthy,
)

PX4_URL = os.environ.get("RTDPD_PX4_URL")
pytestmark = [
    pytest.mark.px4_sitl,
    pytest.mark.skipif(not PX4_URL, reason="set RTDPD_PX4_URL to a running PX4 SITL, e.g. udpin://0.0.0.0:14540"),
]


async def test_px4_sitl_takeoff_offboard_hold_land() -> None:
    assert PX4_URL is not None
    async with connect(PX4_URL, timeout_s=30.0) as drone:
        assert (await drone.system.autopilot_type()).name == "PX4"
        await wait_healthy(drone, 90.0)  # SIH needs ~40 s
        with pytest.raises(OffboardError):
            await drone.offboard.start()  # no set-point yet
        await arm_and_takeoff(drone, 10.0, timeout_s=40.0)
        await start_offboard(drone)
        held = await fly_north_and_hold(drone, 20.0)
        assert max(math.hypot(n, e) for n, e, _ in held) < 0.3
        await drone.offboard.stop()
        await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 5.0, "Hold after offboard.stop()")
        await land_and_disarm(drone, timeout_s=60.0)
