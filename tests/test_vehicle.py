"""The PX4-like test vehicle flown by the real MAVSDK over UDP on loopback."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode
from support import free_udp_port, until, wait_for
from vehicle_flows import (
    arm_and_takeoff,
    connect,
    fly_north_and_hold,
    land_and_disarm,
    mode_is,
    start_offboard,
    wait_healthy,
)

from rtdpd.paper import paper_config
from rtdpd.sim.vehicle import Mode, TestVehicle, VehicleLinkError, parse_udp_address
from rtdpd.sim.vehicle.px4 import ACCEPTED


@pytest.fixture
def vehicle(request: pytest.FixtureRequest) -> Iterator[TestVehicle]:
    """A test vehicle on a free loopback port; ``@pytest.mark.speed(k)`` runs its physics k× faster."""
    marker = request.node.get_closest_marker("speed")
    port = free_udp_port()
    veh = TestVehicle(paper_config(), f"127.0.0.1:{port}", warmup_s=0.5, speed_factor=marker.args[0] if marker else 1.0)
    veh.start()
    veh.url = f"udpin://127.0.0.1:{port}"  # type: ignore[attr-defined]
    yield veh
    veh.stop()


@pytest.mark.realtime
@pytest.mark.speed(4.0)
async def test_mavsdk_flies_the_vehicle_takeoff_offboard_hold_land(vehicle: TestVehicle) -> None:
    """One short flight through the real MAVSDK: what it decodes of the vehicle (autopilot, health,
    parameters, modes in the heartbeat, acks of each action). PX4's behaviour in each mode, its
    failsafes and a ground station's mode changes are tests/test_vcore_virtual.py's, in simulated time."""
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        assert (await drone.system.autopilot_type()).name == "PX4"
        await wait_healthy(drone, 10.0)
        assert await drone.param.get_param_float("COM_OF_LOSS_T") == 1.0
        assert await drone.param.get_param_int("COM_OBL_RC_ACT") == 0
        await arm_and_takeoff(drone, 4.0)
        pos = (await drone.telemetry.position()).relative_altitude_m
        assert 3.5 < pos < 4.5
        await start_offboard(drone)
        sim_offboard = vehicle.sim_s
        held = await fly_north_and_hold(drone, 6.0, hold_s=1.0)
        assert max(math.hypot(n, e) for n, e, _ in held) < 0.3
        assert max(abs(d) for _, _, d in held) < 0.3
        n, e, _ = vehicle.position_ned
        assert abs(n - 6.0) < 0.3 and abs(e) < 0.3
        await drone.offboard.stop()
        await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 3.0, "Hold after offboard.stop()")
        assert vehicle.mode_change_from_gcs(Mode.POSCTL) == ACCEPTED  # a pilot's mode, as MAVSDK names it
        await wait_for(lambda: mode_is(drone, FlightMode.POSCTL), 3.0, "Position in the heartbeat")
        await drone.action.land()
        await wait_for(lambda: mode_is(drone, FlightMode.LAND), 3.0, "Land in the heartbeat")
        await land_and_disarm(drone)
        assert await drone.telemetry.landed_state() is not None
        assert vehicle.landed and not vehicle.armed and abs(vehicle.position_ned[2]) < 0.05
    # The client's velocity commands reached the vehicle (their rate is tools/bench_daemon.py's business).
    flown = [s for s in vehicle.setpoints if s.sim_s >= sim_offboard]
    assert any(s.velocity_ned_mps[0] > 0.5 for s in flown)
    assert [c.mode for c in vehicle.mode_log][:5] == [Mode.TAKEOFF, Mode.HOLD, Mode.OFFBOARD, Mode.HOLD, Mode.POSCTL]


@pytest.mark.realtime
@pytest.mark.speed(5.0)
async def test_gripper_command_is_acknowledged_and_visible(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await drone.param.set_param_float("PD_GRIPPER_TO", 4.0)
        await drone.gripper.grab(1)
        assert vehicle.gripper_grabbed is True and vehicle.gripper_moving
        grab = vehicle.gripper_commands[-1]
        await until(lambda: not vehicle.gripper_moving, 10.0, "the gripper to finish", period_s=0.01)
        assert vehicle.sim_s >= grab.sim_s + 4.0  # PD_GRIPPER_TO of sim time
        assert vehicle.carries_payload
        await drone.gripper.release(1)
        assert vehicle.gripper_grabbed is False
        assert not vehicle.carries_payload  # gone from the dynamics, as through the serial EPM
        assert [(g.instance, g.grab) for g in vehicle.gripper_commands] == [(1, True), (1, False)]


@pytest.mark.realtime
async def test_refusals_faults_and_telemetry_details(vehicle: TestVehicle) -> None:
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
        vehicle.faults.jump_m = 50.0

        async def jumped_50() -> bool:
            return 45.0 < (await drone.telemetry.position_velocity_ned()).position.north_m < 55.0

        await wait_for(jumped_50, 3.0, "a 50 m position jump in telemetry")
        vehicle.faults.corrupt_position = "nan"

        async def nan_north() -> bool:
            return math.isnan((await drone.telemetry.position_velocity_ned()).position.north_m)

        await wait_for(nan_north, 3.0, "a NaN position in telemetry")
        vehicle.faults.corrupt_position = None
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
        assert _mode(vehicle) is not Mode.OFFBOARD
        vehicle.faults.ignore_setpoints = False
        vehicle.faults.refuse_offboard = True  # set-points seen, the mode change refused all the same
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        with pytest.raises(OffboardError) as denied:
            await drone.offboard.start()
        assert denied.value.result.name == "COMMAND_DENIED"
        assert _mode(vehicle) is not Mode.OFFBOARD
        vehicle.faults.refuse_offboard = False
        await drone.action.disarm()
        vehicle.link.faults.delay_s = 0.3  # the parameter protocol survives 0.3 s each way
        assert await drone.param.get_param_float("MPC_ACC_HOR") == 3.0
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


def _mode(vehicle: TestVehicle) -> Mode:
    """The vehicle's mode now (a call, so a type checker does not keep an earlier narrowing)."""
    return vehicle.mode


def test_vehicle_refuses_non_loopback_addresses() -> None:
    assert parse_udp_address("127.0.0.1:14540") == ("127.0.0.1", 14540)
    with pytest.raises(VehicleLinkError, match="only talks on loopback"):
        parse_udp_address("10.0.0.1:14540")
    with pytest.raises(VehicleLinkError, match="HOST:PORT"):
        parse_udp_address("14540")
