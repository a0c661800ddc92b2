"""The PX4-like test vehicle flown by the real MAVSDK over UDP on loopback."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Iterator

import pytest
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, StatusText
from support import free_udp_port, until, wait_for
from vehicle_flows import (
    Drone,
    arm_and_takeoff,
    connect,
    fly_north_and_hold,
    land_and_disarm,
    mode_is,
    start_offboard,
    streaming_velocity,
    wait_healthy,
)

from rtdpd.errors import InvalidArgument
from rtdpd.paper import paper_config
from rtdpd.sim.vehicle import BatteryWarning, Mode, ModeChange, TestVehicle, VehicleLinkError, parse_udp_address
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
        sim_offboard = vehicle.sim_s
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
    # The client's velocity commands reached the vehicle (their rate is tools/bench_daemon.py's business).
    flown = [s for s in vehicle.setpoints if s.sim_s >= sim_offboard]
    assert any(s.velocity_ned_mps[0] > 0.5 for s in flown)


@pytest.mark.realtime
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


@pytest.mark.realtime
async def test_offboard_loss_failsafe_and_return(vehicle: TestVehicle) -> None:
    loss_t = 1.0
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        await drone.param.set_param_int("COM_OBL_RC_ACT", 4)  # Land
        await arm_and_takeoff(drone, 3.0)
        await start_offboard(drone)
    # The client is gone: its 20 Hz stream stopped with it. PX4 counts COM_OF_LOSS_T on its own clock.
    left = await _wait_mode_change(vehicle, Mode.OFFBOARD, 10.0)
    last = vehicle.setpoints[-1]
    assert left.mode is Mode.LAND
    assert loss_t <= left.sim_s - last.sim_s <= loss_t + 0.5
    # PX4 v1.15 goes back to OFFBOARD by itself when set-points resume.
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await wait_for(lambda: mode_is(drone, FlightMode.OFFBOARD), 3.0, "automatic return to OFFBOARD")
        await drone.action.hold()  # a commanded mode ends that intention
        await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 3.0, "Hold")


async def _wait_mode_change(vehicle: TestVehicle, old: Mode, timeout_s: float) -> ModeChange:
    """The first mode change after the vehicle last entered ``old``."""
    await until(lambda: vehicle.mode is not old, timeout_s, f"the vehicle to leave {old.name}", period_s=0.01)
    entered = max(i for i, c in enumerate(vehicle.mode_log) if c.mode is old)
    return vehicle.mode_log[entered + 1]


async def _wait_sim(vehicle: TestVehicle, sim_s: float, timeout_s: float = 20.0) -> None:
    await until(lambda: vehicle.sim_s >= sim_s, timeout_s, f"sim time {sim_s:.1f} s", period_s=0.01)


async def _drain_until(
    vehicle: TestVehicle, per_s: float, check: Callable[[], bool], timeout_s: float, what: str
) -> None:
    """Drain the battery at ``per_s`` of charge per simulated second until ``check`` holds, then stop draining."""
    vehicle.faults.battery_drain_per_s = per_s
    try:
        await until(check, timeout_s, what, period_s=0.01)
    finally:
        vehicle.faults.battery_drain_per_s = 0.0


def _changes_since(vehicle: TestVehicle, change: ModeChange) -> list[Mode]:
    """The modes entered from ``change`` on (inclusive), in order."""
    first = next(i for i, c in enumerate(vehicle.mode_log) if c is change)
    return [c.mode for c in vehicle.mode_log[first:]]


async def _collect_status_texts(drone: Drone, into: list[str]) -> None:
    text: StatusText
    async for text in drone.telemetry.subscribe_status_text():
        into.append(text.text)


@pytest.mark.realtime
@pytest.mark.speed(2.0)
async def test_a_ground_stations_mode_change_stands_while_setpoints_continue(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        await arm_and_takeoff(drone, 3.0)
        await start_offboard(drone)
        async with streaming_velocity(drone, VelocityNedYaw(0.0, 0.0, 0.0, 0.0)):
            assert vehicle.mode_change_from_gcs(Mode.HOLD) == ACCEPTED
            to_hold = vehicle.mode_log[-1]
            assert to_hold.mode is Mode.HOLD
            await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 3.0, "Hold in the heartbeat")
            await _wait_sim(vehicle, to_hold.sim_s + 3.0)
            assert vehicle.setpoints[-1].sim_s > to_hold.sim_s + 2.0  # the set-points did continue
            assert vehicle.mode_change_from_gcs(Mode.POSCTL) == ACCEPTED  # the pilot takes Position
            await wait_for(lambda: mode_is(drone, FlightMode.POSCTL), 3.0, "Position in the heartbeat")
            assert _changes_since(vehicle, to_hold) == [Mode.HOLD, Mode.POSCTL]
            # After an offboard *loss* resumed set-points bring OFFBOARD back, unless the pilot switched meanwhile.
            await drone.offboard.start()
            await wait_for(lambda: mode_is(drone, FlightMode.OFFBOARD), 3.0, "OFFBOARD again")
            vehicle.faults.ignore_setpoints = True
            lost = await _wait_mode_change(vehicle, Mode.OFFBOARD, 10.0)
            assert lost.mode is Mode.POSCTL  # COM_OBL_RC_ACT = 0
            assert vehicle.mode_change_from_gcs(Mode.HOLD) == ACCEPTED
            to_hold = vehicle.mode_log[-1]
            vehicle.faults.ignore_setpoints = False
            await _wait_sim(vehicle, to_hold.sim_s + 3.0)
            assert vehicle.setpoints[-1].sim_s > to_hold.sim_s + 2.0
            assert _changes_since(vehicle, to_hold) == [Mode.HOLD]
    with pytest.raises(InvalidArgument):
        vehicle.mode_change_from_gcs("HOLD")  # type: ignore[arg-type]


@pytest.mark.realtime
@pytest.mark.speed(4.0)
async def test_battery_failsafe_returns_at_critical_and_lands_at_emergency(vehicle: TestVehicle) -> None:
    texts: list[str] = []
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        assert await drone.param.get_param_int("COM_LOW_BAT_ACT") == 0  # PX4's default: warn only
        assert await drone.param.get_param_float("BAT_CRIT_THR") == pytest.approx(0.07)
        await drone.param.set_param_int("COM_LOW_BAT_ACT", 3)  # Return at critical, Land at emergency
        await drone.param.set_param_float("MPC_XY_CRUISE", 1.0)  # a slow Return, long enough to be seen
        collector = asyncio.create_task(_collect_status_texts(drone, texts))
        await arm_and_takeoff(drone, 3.0)
        await start_offboard(drone)
        async with streaming_velocity(drone, VelocityNedYaw(2.0, 0.0, 0.0, 0.0)):  # north, throughout
            await until(lambda: vehicle.position_ned[0] > 5.0, 15.0, "5 m north", period_s=0.01)
            await _drain_until(vehicle, 0.25, lambda: vehicle.battery_warning >= BatteryWarning.LOW, 10.0, "low")
            assert vehicle.mode is Mode.OFFBOARD  # low only warns
            await _drain_until(vehicle, 0.01, lambda: vehicle.battery_failsafe_active, 15.0, "critical")
            hold = vehicle.mode_log[-1]
            assert hold.mode is Mode.HOLD and vehicle.battery_warning is BatteryWarning.CRITICAL
            await until(lambda: vehicle.mode is Mode.RTL, 10.0, "Return after COM_FAIL_ACT_T", period_s=0.01)
            rtl = vehicle.mode_log[-1]
            assert rtl.sim_s - hold.sim_s == pytest.approx(5.0, abs=0.05)  # COM_FAIL_ACT_T of sim time
            north_at_rtl = vehicle.position_ned[0]
            await wait_for(lambda: mode_is(drone, FlightMode.RETURN_TO_LAUNCH), 3.0, "Return in the heartbeat")
            await _wait_sim(vehicle, rtl.sim_s + 2.0)
            assert vehicle.mode is Mode.RTL and vehicle.position_ned[0] < north_at_rtl  # homeward, set-points or not
            await _drain_until(vehicle, 0.05, lambda: vehicle.mode is Mode.LAND, 5.0, "emergency")
            land = vehicle.mode_log[-1]
            assert "emergency" in land.reason and vehicle.battery_warning is BatteryWarning.EMERGENCY
            await wait_for(lambda: mode_is(drone, FlightMode.LAND), 3.0, "Land in the heartbeat")
            await until(lambda: not vehicle.armed, 15.0, "landing and disarm", period_s=0.01)
            assert vehicle.setpoints[-1].sim_s > land.sim_s  # the companion never stopped
        collector.cancel()
    # Disarmed: PX4 shows the last mode a user chose (OFFBOARD), not the failsafe's.
    assert _changes_since(vehicle, hold) == [Mode.HOLD, Mode.RTL, Mode.LAND, Mode.OFFBOARD]
    wanted = [
        "Low battery level, return advised",
        "Critical battery level: switching to Return",
        "Failsafe activated: entering Hold for 5 seconds",
        "Emergency battery level: switching to Land",
    ]
    assert [t for t in texts if t in wanted] == wanted


@pytest.mark.realtime
@pytest.mark.speed(4.0)
async def test_battery_failsafe_lands_and_a_pilot_can_take_over_until_a_worse_level(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await wait_healthy(drone, 10.0)
        await drone.param.set_param_int("COM_LOW_BAT_ACT", 2)  # Land
        await drone.param.set_param_float("COM_FAIL_ACT_T", 0.0)  # no Hold first
        await arm_and_takeoff(drone, 3.0)
        await start_offboard(drone)
        async with streaming_velocity(drone, VelocityNedYaw(0.0, 0.0, 0.0, 0.0)):
            await _drain_until(vehicle, 0.25, lambda: vehicle.battery_warning >= BatteryWarning.LOW, 10.0, "low")
            await _drain_until(vehicle, 0.01, lambda: vehicle.battery_failsafe_active, 15.0, "critical")
            land = vehicle.mode_log[-1]
            assert land.mode is Mode.LAND and "critical" in land.reason  # at once, no Hold
            assert vehicle.mode_change_from_gcs(Mode.HOLD) == ACCEPTED  # the pilot takes over
            to_hold = vehicle.mode_log[-1]
            assert not vehicle.battery_failsafe_active
            await wait_for(lambda: mode_is(drone, FlightMode.HOLD), 3.0, "Hold in the heartbeat")
            await _wait_sim(vehicle, to_hold.sim_s + 2.0)
            assert vehicle.mode is Mode.HOLD  # neither the failsafe nor the set-points take it back
            await _drain_until(vehicle, 0.01, lambda: vehicle.mode is Mode.LAND, 15.0, "emergency")
            again = vehicle.mode_log[-1]
            assert "emergency" in again.reason
            await wait_for(lambda: mode_is(drone, FlightMode.LAND), 3.0, "Land in the heartbeat")
            await until(lambda: not vehicle.armed, 15.0, "landing and disarm", period_s=0.01)
            assert vehicle.setpoints[-1].sim_s > again.sim_s  # set-points flowed throughout
    assert _changes_since(vehicle, land) == [Mode.LAND, Mode.HOLD, Mode.LAND, Mode.HOLD]


@pytest.mark.realtime
@pytest.mark.speed(5.0)
async def test_gripper_command_is_acknowledged_and_visible(vehicle: TestVehicle) -> None:
    async with connect(vehicle.url) as drone:  # type: ignore[attr-defined]
        await drone.param.set_param_float("PD_GRIPPER_TO", 10.0)
        await drone.gripper.grab(1)
        assert vehicle.gripper_grabbed is True and vehicle.gripper_moving
        grab = vehicle.gripper_commands[-1]
        await until(lambda: not vehicle.gripper_moving, 10.0, "the gripper to finish", period_s=0.01)
        assert vehicle.sim_s >= grab.sim_s + 10.0  # PD_GRIPPER_TO of sim time
        assert vehicle.carries_payload
        await drone.gripper.release(1)
        assert vehicle.gripper_grabbed is False
        assert not vehicle.carries_payload  # gone from the dynamics, as through the serial EPM
        assert [(g.instance, g.grab) for g in vehicle.gripper_commands] == [(1, True), (1, False)]


@pytest.mark.realtime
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
        vehicle.faults.jump_m = 50.0

        async def jumped_50() -> bool:
            return 45.0 < (await drone.telemetry.position_velocity_ned()).position.north_m < 55.0

        await wait_for(jumped_50, 3.0, "a 50 m position jump in telemetry")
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


def test_vehicle_refuses_non_loopback_addresses() -> None:
    assert parse_udp_address("127.0.0.1:14540") == ("127.0.0.1", 14540)
    with pytest.raises(VehicleLinkError, match="only talks on loopback"):
        parse_udp_address("10.0.0.1:14540")
    with pytest.raises(VehicleLinkError, match="HOST:PORT"):
        parse_udp_address("14540")
