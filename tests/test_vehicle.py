"""The PX4-like test vehicle flown by the real MAVSDK over UDP on loopback."""

from __future__ import annotations

import asyncio
import math
import statistics
import time
from collections.abc import Iterator

import pytest
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode
from vehicle_flows import (
    arm_and_takeoff,
    connect,
    fly_north_and_hold,
    free_udp_port,
    land_and_disarm,
    mode_is,
    start_offboard,
    wait_for,
    wait_healthy,
)

from rtdpd.config import Config
from rtdpd.sim.vehicle import Mode, TestVehicle, VehicleLinkError, parse_udp_address


@pytest.fixture
def vehicle(request: pytest.FixtureRequest) -> Iterator[TestVehicle]:
    """A test vehicle on a free loopback port; ``@pytest.mark.speed(k)`` runs its physics k× faster."""
    marker = request.node.get_closest_marker("speed")
    port = free_udp_port()
    veh = TestVehicle(Config(), f"127.0.0.1:{port}", warmup_s=0.5, speed_factor=marker.args[0] if marker else 1.0)
    veh.start()
    veh.url = f"udpin://127.0.0.1:{port}"  # type: ignore[attr-defined]
    yield veh
    veh.stop()


@pytest.mark.speed(2.0)
async def test_mavsdk_flies_the_vehicle_takeoff_offboard_hold_land(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        assert (await drone.system.autopilot_type()).name == "PX4"
        await wait_healthy(drone, 10.0)
        assert await drone.param.get_param_float("COM_OF_LOSS_T") == 1.0
        assert await drone.param.get_param_int("COM_OBL_RC_ACT") == 0
        await arm_and_takeoff(drone, 10.0)
        pos = (await drone.telemetry.position()).relative_altitude_m
        assert 9.5 < pos < 10.5
        await start_offboard(drone)
        t_offboard = time.monotonic()
        held = await fly_north_and_hold(drone, 20.0)
        assert max(math.hypot(n, e) for n, e, _ in held) < 0.3
        assert max(abs(d) for _, _, d in held) < 0.3
        n, e, _ = vehicle.position_ned
        assert abs(n - 20.0) < 0.3 and abs(e) < 0.3
        await drone.offboard.stop()
        await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 3.0, "Hold after offboard.stop()")
        await land_and_disarm(drone)
        assert await drone.telemetry.landed_state() is not None
        assert vehicle.landed and not vehicle.armed and abs(vehicle.position_ned[2]) < 0.05
    # The vehicle saw MAVSDK's set-points at about 20 Hz: measure them on the receiving side.
    gaps = [
        b.wall_s - a.wall_s
        for a, b in zip(vehicle.setpoints, vehicle.setpoints[1:], strict=False)
        if a.wall_s >= t_offboard
    ]
    assert len(gaps) > 100
    assert 0.03 < statistics.median(gaps) < 0.06


async def test_offboard_needs_setpoints(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        await drone.action.arm()
        await wait_for(drone.telemetry.armed, 3.0, "armed")
        with pytest.raises(OffboardError) as no_setpoint:  # MAVSDK's own check
            await drone.offboard.start()
        assert no_setpoint.value.result.name == "NO_SETPOINT_SET"
        vehicle.faults.ignore_setpoints = True  # the vehicle never sees them
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        with pytest.raises(OffboardError) as refused:
            await drone.offboard.start()
        assert refused.value.result.name == "COMMAND_DENIED"
        assert vehicle.mode is not Mode.OFFBOARD
        await drone.action.disarm()


async def test_offboard_loss_failsafe_and_return(vehicle: TestVehicle) -> None:
    loss_t = 1.0
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        await drone.param.set_param_int("COM_OBL_RC_ACT", 4)  # Land
        await arm_and_takeoff(drone, 3.0)
        await start_offboard(drone)
    # The client is gone: its 20 Hz stream stopped with it.
    left = await _wait_mode_change(vehicle, Mode.OFFBOARD, loss_t + 2.0)
    last = vehicle.setpoints[-1].wall_s
    assert left.mode is Mode.LAND
    assert loss_t - 0.05 <= left.wall_s - last <= loss_t + 0.2
    # PX4 v1.15 goes back to OFFBOARD by itself when set-points resume.
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await wait_for(lambda: mode_is(drone, FlightMode.OFFBOARD), 3.0, "automatic return to OFFBOARD")
        await drone.action.hold()  # a commanded mode ends that intention
        await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 3.0, "Hold")


class _ModeChange:
    def __init__(self, wall_s: float, mode: Mode) -> None:
        self.wall_s, self.mode = wall_s, mode


async def _wait_mode_change(vehicle: TestVehicle, old: Mode, timeout_s: float) -> _ModeChange:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if vehicle.mode is not old:
            wall, mode, _ = vehicle.mode_log[-1]
            return _ModeChange(wall, mode)
        await asyncio.sleep(0.01)
    raise AssertionError(f"the vehicle stayed in {old.name} for {timeout_s} s")


async def test_gripper_command_is_acknowledged_and_visible(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await drone.gripper.grab(1)
        assert vehicle.gripper_grabbed is True and vehicle.gripper_moving
        await drone.gripper.release(1)
        assert vehicle.gripper_grabbed is False
        assert [g for _, _, g in vehicle.gripper_commands] == [True, False]


async def test_faults_and_telemetry_details(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        battery = await drone.telemetry.battery()
        assert battery.voltage_v > 15.0 and math.isnan(battery.current_battery_a)  # unknown, as SITL
        vehicle.faults.deny_arming = True
        with pytest.raises(ActionError):
            await drone.action.arm()
        vehicle.faults.deny_arming = False
        await drone.telemetry.set_rate_position_velocity_ned(10.0)
        vehicle.faults.corrupt_position = "jump"

        async def jumped() -> bool:
            return (await drone.telemetry.position_velocity_ned()).position.north_m > 400.0

        await wait_for(jumped, 3.0, "a 500 m position jump in telemetry")
        vehicle.faults.corrupt_position = "nan"

        async def nan_north() -> bool:
            return math.isnan((await drone.telemetry.position_velocity_ned()).position.north_m)

        await wait_for(nan_north, 3.0, "a NaN position in telemetry")
        vehicle.faults.corrupt_position = None
        vehicle.faults.refuse_offboard = True
        await drone.action.arm()
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        with pytest.raises(OffboardError):
            await drone.offboard.start()
        vehicle.faults.refuse_offboard = False
        await drone.action.disarm()
        vehicle.link.faults.delay_s = 0.3
        t0 = time.monotonic()
        assert await drone.param.get_param_float("MPC_ACC_HOR") == 3.0
        assert time.monotonic() - t0 >= 0.6  # both ways delayed
        vehicle.link.faults.delay_s = 0.0
        vehicle.drop_link(3.5)

        async def disconnected() -> bool:
            return not await drone.system.is_connected()

        await wait_for(disconnected, 5.0, "MAVSDK to notice the dropped link")
        await wait_for(drone.system.is_connected, 5.0, "the link to come back")
        vehicle.faults.battery_drain_per_s = 0.5

        async def drained() -> bool:
            return (await drone.telemetry.battery()).remaining_percent < 80.0

        await wait_for(drained, 6.0, "the battery to drain")


def test_vehicle_refuses_non_loopback_addresses() -> None:
    assert parse_udp_address("127.0.0.1:14540") == ("127.0.0.1", 14540)
    with pytest.raises(VehicleLinkError, match="only talks on loopback"):
        parse_udp_address("10.0.0.1:14540")
    with pytest.raises(VehicleLinkError, match="HOST:PORT"):
        parse_udp_address("14540")
