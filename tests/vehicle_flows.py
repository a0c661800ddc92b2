"""Flight steps with the real MAVSDK, shared by the test-vehicle tests and the opt-in PX4 SITL
tests (they assert only on what MAVSDK reports, so they run against either)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.gripper import GripperAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from support import wait_for


@dataclass
class Drone:
    system: Any
    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync
    param: ParamAsync
    gripper: GripperAsync


@contextlib.asynccontextmanager
async def connect(url: str, timeout_s: float = 10.0) -> AsyncIterator[Drone]:
    """A MAVSDK companion-computer client connected to the first autopilot at ``url``."""
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=timeout_s)
        assert system is not None, f"no autopilot on {url} within {timeout_s} s"
        yield Drone(
            system,
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
            ParamAsync(system),
            GripperAsync(system),
        )


async def wait_healthy(drone: Drone, timeout_s: float) -> None:
    async def ok() -> bool:
        h = await drone.telemetry.health()
        return bool(h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok and h.is_armable)

    await wait_for(ok, timeout_s, "health: local/global/home position and armable")


async def mode_is(drone: Drone, mode: FlightMode) -> bool:
    return await drone.telemetry.flight_mode() == mode


async def arm_and_takeoff(drone: Drone, altitude_m: float, timeout_s: float = 30.0) -> None:
    await drone.action.set_takeoff_altitude(altitude_m)
    await drone.action.arm()
    await wait_for(drone.telemetry.armed, 3.0, "armed")
    await drone.action.takeoff()

    async def up() -> bool:
        pv = await drone.telemetry.position_velocity_ned()
        return -pv.position.down_m > altitude_m - 0.5 and await mode_is(drone, FlightMode.HOLD)

    await wait_for(up, timeout_s, f"takeoff to {altitude_m} m and Hold")


async def start_offboard(drone: Drone) -> None:
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    await wait_for(lambda: mode_is(drone, FlightMode.OFFBOARD), 3.0, "OFFBOARD in the heartbeat")


async def fly_north_and_hold(drone: Drone, metres: float, hold_s: float = 3.0) -> list[tuple[float, float, float]]:
    """Velocity set-points with position feedback to ``metres`` north of the start, then hold;
    returns the positions seen during the hold."""
    start = (await drone.telemetry.position_velocity_ned()).position
    target_n, target_e, target_d = start.north_m + metres, start.east_m, start.down_m
    held: list[tuple[float, float, float]] = []
    t_end = None
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        pv = await drone.telemetry.position_velocity_ned()
        p, vel = pv.position, pv.velocity
        err = (target_n - p.north_m, target_e - p.east_m, target_d - p.down_m)
        v = [max(-3.0, min(3.0, 0.5 * c)) for c in err]
        await drone.offboard.set_velocity_ned(VelocityNedYaw(v[0], v[1], v[2], 0.0))
        settled = math.hypot(err[0], err[1]) < 0.15 and math.hypot(vel.north_m_s, vel.east_m_s) < 0.15
        if t_end is None and settled:
            t_end = time.monotonic() + hold_s
        if t_end is not None:
            held.append((p.north_m - target_n, p.east_m - target_e, p.down_m - target_d))
            if time.monotonic() >= t_end:
                return held
        await asyncio.sleep(0.05)
    raise AssertionError(f"did not reach {metres} m north within 60 s")


async def land_and_disarm(drone: Drone, timeout_s: float = 40.0) -> None:
    await drone.action.land()

    async def disarmed() -> bool:
        return not await drone.telemetry.armed()

    await wait_for(disarmed, timeout_s, "landing and disarm")
