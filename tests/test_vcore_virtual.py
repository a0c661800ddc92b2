"""The test vehicle on its virtual port: no wire, no thread, stepped in simulated time."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from rtdpd import clock
from rtdpd.errors import InvalidArgument, VehicleLinkError
from rtdpd.paper import paper_config
from rtdpd.sim.vehicle import BatteryWarning, Mode, ModeChange, TestVehicle, VirtualPort
from rtdpd.sim.vehicle.link import mavlink
from rtdpd.sim.vehicle.px4 import ACCEPTED, MODE_FLAG_ARMED, MODE_FLAG_CUSTOM, TEMPORARILY_REJECTED

pytestmark = pytest.mark.virtual  # the test vehicle flown in simulated time

SETPOINT_PERIOD_S = 0.05  # MAVSDK's offboard plugin re-sends at 20 Hz
VELOCITY_MASK = 0x09C7  # set_velocity_ned


class Client:
    """A companion computer on the virtual port: collects what the vehicle sends, in arrival order."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.vehicle = vehicle
        self.port: VirtualPort = vehicle.port
        self.received: list[tuple[float, Any]] = []
        self.port.on_message = lambda msg: self.received.append((clock.now(), msg))
        self.velocity: tuple[float, float, float] | None = None
        self._next_setpoint = 0.0

    def of_type(self, kind: str) -> list[Any]:
        return [m for _, m in self.received if m.get_type() == kind]

    def command(self, command: int, *params: float) -> int:
        """A COMMAND_LONG to the autopilot; the result of its COMMAND_ACK (sent at once)."""
        full = [*params, *[0.0] * (7 - len(params))]
        acks_before = len(self.of_type("COMMAND_ACK"))
        self.port.deliver(self.port.client.command_long_encode(1, 1, command, 0, *full))
        self.vehicle.step_to(self.vehicle.sim_s)
        acks = self.of_type("COMMAND_ACK")[acks_before:]
        assert [a.command for a in acks] == [command]
        return int(acks[0].result)

    def fly(self, seconds: float, until: str | Callable[[], bool] | None = None) -> None:
        """Step ``seconds`` of simulated time in 10 ms ticks, streaming the current set-point at 20 Hz;
        stop early once the vehicle is in mode ``until`` (a name) or ``until()`` holds."""
        end = self.vehicle.sim_s + seconds
        while self.vehicle.sim_s < end - 1e-9:
            if self.velocity is not None and self.vehicle.sim_s >= self._next_setpoint - 1e-9:
                t_ms, frame = int(self.vehicle.sim_s * 1000), mavlink.MAV_FRAME_LOCAL_NED
                zeros = (0.0, 0.0, 0.0)
                setpoint = self.port.client.set_position_target_local_ned_encode(
                    t_ms, 1, 1, frame, VELOCITY_MASK, *zeros, *self.velocity, *zeros, 0.0, 0.0
                )
                self.port.deliver(setpoint)
                self._next_setpoint = self.vehicle.sim_s + SETPOINT_PERIOD_S
            self.vehicle.step_to(min(end, self.vehicle.sim_s + 0.01))
            if isinstance(until, str) and self.vehicle.mode.name == until:
                return
            if callable(until) and until():
                return

    def fly_until(self, check: Callable[[], bool], within_s: float, what: str) -> None:
        """``fly`` until ``check()`` holds; fail after ``within_s`` simulated seconds."""
        self.fly(within_s, until=check)
        assert check(), f"{what} within {within_s} s of simulated time"

    def heartbeat_mode(self) -> Mode | None:
        """The mode the last HEARTBEAT showed the companion (what MAVSDK's flight_mode decodes)."""
        custom = self.of_type("HEARTBEAT")[-1].custom_mode
        return next((m for m in Mode if m.custom_mode == custom), None)


def mode(vehicle: TestVehicle) -> Mode:
    """The vehicle's mode now (a call, so a type checker does not keep an earlier narrowing)."""
    return vehicle.mode


def warning(vehicle: TestVehicle) -> BatteryWarning:
    """The vehicle's battery warning now (a call, as ``mode``)."""
    return vehicle.battery_warning


@pytest.fixture
def client() -> Iterator[Client]:
    vehicle = TestVehicle.virtual(paper_config(), warmup_s=1.0)
    with clock.installed(vehicle.sim_clock):
        yield Client(vehicle)
    vehicle.stop()


def test_arm_takeoff_offboard_land_through_the_virtual_port(client: Client) -> None:
    veh = client.vehicle
    client.fly(0.5)
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == TEMPORARILY_REJECTED  # warming up
    client.fly(1.0)
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == ACCEPTED
    assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == ACCEPTED
    client.fly(10.0, until="HOLD")
    assert mode(veh) is Mode.HOLD and -2.7 < veh.position_ned[2] < -2.3  # MIS_TAKEOFF_ALT 2.5 m
    takeoff_s = veh.sim_s
    assert 1.5 < takeoff_s - 1.5 < 5.0  # climbed at MPC_TKO_SPEED

    client.velocity = (2.0, 0.0, 0.0)
    client.fly(0.3)
    main, sub = Mode.OFFBOARD.value
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, float(MODE_FLAG_CUSTOM), float(main), float(sub)) == ACCEPTED
    client.fly(8.0)
    n, e, d = veh.position_ned
    assert mode(veh) is Mode.OFFBOARD and 8.0 < n < 16.0 and abs(e) < 0.5 and abs(d + 2.5) < 0.5
    assert 1.5 < veh.velocity_ned[0] < 2.1  # PX4's velocity loop lags a little (drag, slow integrator)
    assert len(veh.setpoints_since(takeoff_s)) == pytest.approx(8.3 / SETPOINT_PERIOD_S, abs=3)

    client.velocity = (0.0, 0.0, 0.0)
    client.fly(4.0)
    assert client.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    client.velocity = None
    client.fly(30.0, until="OFFBOARD")  # disarmed after COM_DISARM_LAND: PX4 shows the user's mode again
    assert not veh.armed and veh.landed and veh.position_ned[2] == 0.0
    assert [c.mode for c in veh.mode_log] == [Mode.TAKEOFF, Mode.HOLD, Mode.OFFBOARD, Mode.LAND, Mode.OFFBOARD]
    assert all(c.wall_s == c.sim_s for c in veh.mode_log)  # stamped on the installed (simulated) clock

    # What the companion saw: PX4's heartbeat at 1 Hz with the armed flag while flying, the landed state.
    beats = [(t, m) for t, m in client.received if m.get_type() == "HEARTBEAT"]
    assert len(beats) == pytest.approx(veh.sim_s, abs=2)
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for _, m in beats)
    armed = [t for t, m in beats if m.base_mode & MODE_FLAG_ARMED]
    assert armed and takeoff_s - 5.0 < armed[0] < takeoff_s
    states = [m.landed_state for m in client.of_type("EXTENDED_SYS_STATE")]
    assert states[0] == 1 and 3 in states and 2 in states and 4 in states and states[-1] == 1
    attitude = [t for t, m in client.received if m.get_type() == "ATTITUDE"]
    assert 40.0 < len(attitude) / veh.sim_s <= 50.0  # PX4's 50 Hz, on 2 ms steps
    assert any("Armed" in m.text for m in client.of_type("STATUSTEXT"))


def test_link_faults_apply_on_the_virtual_port(client: Client) -> None:
    veh = client.vehicle
    client.fly(1.5)
    client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
    client.fly(10.0, until="HOLD")
    client.velocity = (1.0, 0.0, 0.0)
    client.fly(0.3)
    main, sub = Mode.OFFBOARD.value
    client.command(mavlink.MAV_CMD_DO_SET_MODE, float(MODE_FLAG_CUSTOM), float(main), float(sub))
    client.fly(2.0)

    cut_s = veh.sim_s
    seen = len(client.received)
    veh.drop_link(3.0)  # on the installed clock: 3 s of simulated time
    client.fly(2.0)
    assert len(client.received) == seen  # nothing reaches the companion ...
    assert mode(veh) is Mode.POSCTL  # ... nor the vehicle: offboard loss after COM_OF_LOSS_T (COM_OBL_RC_ACT 0)
    loss = veh.mode_log[-1]
    assert loss.reason.startswith("offboard loss")
    assert 0.95 <= loss.sim_s - cut_s < 1.1  # the last set-point came up to 50 ms before the cut
    client.fly(1.5)
    assert mode(veh) is Mode.OFFBOARD  # set-points arrive again: PX4 goes back to OFFBOARD by itself
    assert veh.mode_log[-1].reason == "offboard setpoints resumed" and veh.mode_log[-1].sim_s >= cut_s + 3.0

    veh.port.faults.delay_s = 0.2  # latency: the ack comes 0.2 s after the command, both ways
    veh.port.deliver(veh.port.client.command_long_encode(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
    sent_s = veh.sim_s
    client.fly(0.5)
    assert mode(veh) is Mode.LAND
    acks = [t for t, m in client.received if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_NAV_LAND]
    ack_s = acks[0]
    assert 0.39 < ack_s - sent_s < 0.45

    veh.port.faults.delay_s = 0.0
    client.fly(0.3)  # what was sent with the latency still arrives
    veh.port.faults.drop_fraction = 1.0  # every message lost, both ways
    seen, delivered = len(client.received), veh.port.delivered
    client.fly(1.0)  # the companion keeps streaming set-points: none arrives
    assert len(client.received) == seen and veh.port.delivered == delivered
    veh.port.faults.drop_fraction = 0.0
    veh.unplug()
    seen = len(client.received)
    client.fly(1.0)
    assert len(client.received) == seen
    veh.replug()
    client.fly(1.0)
    assert len(client.received) > seen


def test_virtual_vehicle_without_sink_queues_and_refuses_a_thread_while_stepping() -> None:
    vehicle = TestVehicle.virtual(paper_config(), warmup_s=0.0)
    with clock.installed(vehicle.sim_clock):
        vehicle.step_to(2.0)
        kinds = [m.get_type() for m in vehicle.port.drain()]
        assert kinds.count("HEARTBEAT") == 2 and "GLOBAL_POSITION_INT" in kinds and "BATTERY_STATUS" in kinds
        assert vehicle.port.drain() == []
        vehicle.advance(1.0)  # a virtual vehicle's advance steps its messages too
        assert vehicle.sim_s == pytest.approx(3.0)
        assert [m.get_type() for m in vehicle.port.drain()].count("HEARTBEAT") == 1
    with pytest.raises(VehicleLinkError):
        TestVehicle(paper_config(), None).port  # noqa: B018  (an offline vehicle has no port)


def _fly_offboard(client: Client, velocity: tuple[float, float, float]) -> None:
    """Arm, take off and be in OFFBOARD at ``velocity`` (set-points streaming)."""
    client.fly(1.5)
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == ACCEPTED
    assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == ACCEPTED
    client.fly(10.0, until="HOLD")
    client.velocity = velocity
    client.fly(0.3)
    main, sub = Mode.OFFBOARD.value
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, float(MODE_FLAG_CUSTOM), float(main), float(sub)) == ACCEPTED


def test_battery_failsafe_holds_then_returns_and_set_points_do_not_take_it_back(client: Client) -> None:
    veh = client.vehicle
    veh.set_param("COM_LOW_BAT_ACT", 3)  # Return at critical, Land at emergency
    _fly_offboard(client, (2.0, 0.0, 0.0))
    client.fly(4.0)  # away from home, so that Return has somewhere to fly
    veh._battery.soc = 0.10  # below BAT_LOW_THR 0.15: a warning only
    client.fly(0.5)
    assert mode(veh) is Mode.OFFBOARD and not veh.battery_failsafe_active
    assert any(m.text.startswith("Low battery level") for m in client.of_type("STATUSTEXT"))
    veh._battery.soc = 0.068  # below BAT_CRIT_THR 0.07 (and above BAT_EMERGEN_THR 0.05 for a while)
    client.fly(0.5)
    hold = veh.mode_log[-1]
    assert mode(veh) is Mode.HOLD and veh.battery_failsafe_active and "then RTL" in hold.reason
    client.fly(5.0)  # COM_FAIL_ACT_T: the Hold lasts 5 s of simulated time, set-points or not
    assert mode(veh) is Mode.RTL and veh.mode_log[-1].sim_s == pytest.approx(hold.sim_s + 5.0, abs=0.02)
    client.fly(1.0)
    assert mode(veh) is Mode.RTL  # set-points keep coming: PX4 stays in the failsafe's Return
    assert client.of_type("HEARTBEAT")[-1].system_status == 5  # MAV_STATE_CRITICAL during a failsafe
    assert veh.mode_change_from_gcs(Mode.HOLD) == ACCEPTED  # a user's mode change takes over
    client.fly(0.5)
    assert mode(veh) is Mode.HOLD and not veh.battery_failsafe_active


def test_parameters_and_stream_rates_over_the_virtual_port(client: Client) -> None:
    veh, port = client.vehicle, client.port
    assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_HOME_POSITION)) == 2  # DENIED
    client.fly(1.5)  # warmed up: home is set
    assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_HOME_POSITION)) == ACCEPTED
    assert client.of_type("HOME_POSITION")

    # PX4 encodes INT32 parameters bytewise in PARAM_SET's float: 4 is the float whose bytes are int 4.
    as_float = struct.unpack("<f", struct.pack("<i", 4))[0]
    port.deliver(port.client.param_set_encode(1, 1, b"COM_OBL_RC_ACT", as_float, 6))
    veh.step_to(veh.sim_s)
    echo = client.of_type("PARAM_VALUE")[-1]
    assert echo.param_id == "COM_OBL_RC_ACT" and veh.params["COM_OBL_RC_ACT"].value == 4
    port.deliver(port.client.param_set_encode(1, 1, b"COM_OBL_RC_ACT", 3.0, 9))  # wrong type: PX4 stays silent
    veh.step_to(veh.sim_s)
    assert len(client.of_type("PARAM_VALUE")) == 1 and veh.params["COM_OBL_RC_ACT"].value == 4

    interval = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_ATTITUDE), 1e5)
    assert interval == ACCEPTED
    start, before = veh.sim_s, len(client.of_type("ATTITUDE"))
    client.fly(2.0)
    assert len(client.of_type("ATTITUDE")) - before == pytest.approx(2.0 / 0.1, abs=1)  # 10 Hz now
    assert veh.sim_s == pytest.approx(start + 2.0)

    _fly_offboard(client, (0.0, 0.0, 0.0))
    client.fly(1.0)
    client.velocity = None  # the companion is gone: COM_OBL_RC_ACT 4 lands, COM_OF_LOSS_T after its last set-point
    client.fly(1.5)
    lost = veh.mode_log[-1]
    assert mode(veh) is Mode.LAND and lost.reason == "offboard loss, COM_OBL_RC_ACT=4"
    assert 1.0 <= lost.sim_s - veh.setpoints[-1].sim_s <= 1.0 + 0.05
    client.fly(1.0)  # PX4's heartbeat is 1 Hz
    assert client.heartbeat_mode() is Mode.LAND
    client.velocity = (0.0, 0.0, 0.0)  # it is back: PX4 v1.15 returns to OFFBOARD by itself
    client.fly(0.5)
    assert mode(veh) is Mode.OFFBOARD and veh.mode_log[-1].reason == "offboard setpoints resumed"
    main, sub = Mode.HOLD.value  # a commanded mode ends that intention, set-points or not
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, float(MODE_FLAG_CUSTOM), float(main), float(sub)) == ACCEPTED
    client.fly(2.0)
    assert mode(veh) is Mode.HOLD and client.heartbeat_mode() is Mode.HOLD
    assert [c.mode for c in veh.mode_log[-3:]] == [Mode.LAND, Mode.OFFBOARD, Mode.HOLD]


def test_a_virtual_ground_station_link_beside_the_offboard_one() -> None:
    veh = TestVehicle.virtual(paper_config(), warmup_s=0.0, gcs_virtual=True)
    companion, gcs = veh.port, veh.gcs_port
    with clock.installed(veh.sim_clock):
        veh.step_to(1.0)
        gcs_kinds = [m.get_type() for m in gcs.drain()]
        assert gcs_kinds.count("HEARTBEAT") == 1 and gcs_kinds.count("ATTITUDE") == 15  # GCS rates: 15 Hz
        assert [m.get_type() for m in companion.drain()].count("ATTITUDE") == 50
        main, sub = Mode.POSCTL.value
        gcs.deliver(gcs.client.command_long_encode(1, 1, 176, 0, 1.0, main, sub, 0, 0, 0, 0))
        veh.step_to(veh.sim_s)
        acks = [m for m in gcs.drain() if m.get_type() == "COMMAND_ACK"]
        assert [(a.result, a.target_system) for a in acks] == [(ACCEPTED, 255)]  # answered on the GCS link
        assert mode(veh) is Mode.POSCTL
        assert not [m for m in companion.drain() if m.get_type() == "COMMAND_ACK"]

        # PX4's forwarding: a message for the ground station reaches it once it has been heard (it has).
        companion.deliver(companion.client.command_ack_encode(31000, 0, 0, 0, 255, 190))
        veh.step_to(veh.sim_s)
        forwarded = [m for m in gcs.drain() if m.get_type() == "COMMAND_ACK"]
        assert [(m.command, m.get_srcSystem(), m.get_srcComponent()) for m in forwarded] == [(31000, 245, 190)]
    veh.stop()
    with pytest.raises(VehicleLinkError):
        TestVehicle.virtual(paper_config()).gcs_port  # noqa: B018  (no GCS link asked for)


def _changes_since(vehicle: TestVehicle, change: ModeChange) -> list[Mode]:
    """The modes entered from ``change`` on (inclusive), in order."""
    first = next(i for i, c in enumerate(vehicle.mode_log) if c is change)
    return [c.mode for c in vehicle.mode_log[first:]]


def test_a_ground_stations_mode_change_stands_while_setpoints_continue(client: Client) -> None:
    veh = client.vehicle
    _fly_offboard(client, (0.0, 0.0, 0.0))
    client.fly(1.0)
    assert veh.mode_change_from_gcs(Mode.HOLD) == ACCEPTED
    to_hold = veh.mode_log[-1]
    assert to_hold.mode is Mode.HOLD
    client.fly(3.0)
    assert client.heartbeat_mode() is Mode.HOLD
    assert veh.setpoints[-1].sim_s > to_hold.sim_s + 2.0  # the set-points did continue
    assert veh.mode_change_from_gcs(Mode.POSCTL) == ACCEPTED  # the pilot takes Position
    client.fly(1.0)
    assert client.heartbeat_mode() is Mode.POSCTL
    assert _changes_since(veh, to_hold) == [Mode.HOLD, Mode.POSCTL]
    # After an offboard *loss* resumed set-points bring OFFBOARD back, unless the pilot switched meanwhile.
    main, sub = Mode.OFFBOARD.value
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, float(MODE_FLAG_CUSTOM), float(main), float(sub)) == ACCEPTED
    veh.faults.ignore_setpoints = True
    client.fly_until(lambda: mode(veh) is not Mode.OFFBOARD, 3.0, "the offboard loss")
    assert veh.mode_log[-1].mode is Mode.POSCTL  # COM_OBL_RC_ACT = 0
    assert veh.mode_change_from_gcs(Mode.HOLD) == ACCEPTED
    to_hold = veh.mode_log[-1]
    veh.faults.ignore_setpoints = False
    client.fly(3.0)
    assert veh.setpoints[-1].sim_s > to_hold.sim_s + 2.0
    assert _changes_since(veh, to_hold) == [Mode.HOLD] and client.heartbeat_mode() is Mode.HOLD
    with pytest.raises(InvalidArgument):
        veh.mode_change_from_gcs("HOLD")  # type: ignore[arg-type]


def _drain_until(client: Client, per_s: float, check: Callable[[], bool], within_s: float, what: str) -> None:
    """Drain the battery at ``per_s`` of charge per simulated second until ``check`` holds, then stop draining."""
    client.vehicle.faults.battery_drain_per_s = per_s
    try:
        client.fly_until(check, within_s, what)
    finally:
        client.vehicle.faults.battery_drain_per_s = 0.0


def test_battery_failsafe_returns_at_critical_and_lands_at_emergency(client: Client) -> None:
    veh = client.vehicle
    veh.set_param("COM_LOW_BAT_ACT", 3)  # Return at critical, Land at emergency
    veh.set_param("MPC_XY_CRUISE", 1.0)  # a slow Return, long enough to be seen
    _fly_offboard(client, (2.0, 0.0, 0.0))  # north, throughout
    client.fly_until(lambda: veh.position_ned[0] > 5.0, 15.0, "5 m north")
    _drain_until(client, 0.25, lambda: veh.battery_warning >= BatteryWarning.LOW, 5.0, "low")
    assert mode(veh) is Mode.OFFBOARD  # low only warns
    _drain_until(client, 0.01, lambda: veh.battery_failsafe_active, 15.0, "critical")
    hold = veh.mode_log[-1]
    assert hold.mode is Mode.HOLD and veh.battery_warning is BatteryWarning.CRITICAL
    client.fly_until(lambda: mode(veh) is Mode.RTL, 6.0, "Return after COM_FAIL_ACT_T")
    rtl = veh.mode_log[-1]
    assert rtl.sim_s - hold.sim_s == pytest.approx(5.0, abs=0.05)  # COM_FAIL_ACT_T of sim time
    north_at_rtl = veh.position_ned[0]
    client.fly(2.0)
    assert client.heartbeat_mode() is Mode.RTL
    assert mode(veh) is Mode.RTL and veh.position_ned[0] < north_at_rtl  # homeward, set-points or not
    _drain_until(client, 0.05, lambda: mode(veh) is Mode.LAND, 5.0, "emergency")
    land = veh.mode_log[-1]
    assert "emergency" in land.reason and warning(veh) is BatteryWarning.EMERGENCY
    client.fly(1.0)  # PX4's heartbeat is 1 Hz
    assert client.heartbeat_mode() is Mode.LAND
    client.fly_until(lambda: not veh.armed, 20.0, "landing and disarm")
    assert veh.setpoints[-1].sim_s > land.sim_s  # the companion never stopped
    # Disarmed: PX4 shows the last mode a user chose (OFFBOARD), not the failsafe's.
    assert _changes_since(veh, hold) == [Mode.HOLD, Mode.RTL, Mode.LAND, Mode.OFFBOARD]
    wanted = [
        "Low battery level, return advised",
        "Critical battery level: switching to Return",
        "Failsafe activated: entering Hold for 5 seconds",
        "Emergency battery level: switching to Land",
    ]
    texts = [m.text for m in client.of_type("STATUSTEXT")]
    assert [t for t in texts if t in wanted] == wanted


def test_battery_failsafe_lands_and_a_pilot_can_take_over_until_a_worse_level(client: Client) -> None:
    veh = client.vehicle
    veh.set_param("COM_LOW_BAT_ACT", 2)  # Land
    veh.set_param("COM_FAIL_ACT_T", 0.0)  # no Hold first
    _fly_offboard(client, (0.0, 0.0, 0.0))
    _drain_until(client, 0.25, lambda: veh.battery_warning >= BatteryWarning.LOW, 5.0, "low")
    _drain_until(client, 0.01, lambda: veh.battery_failsafe_active, 15.0, "critical")
    land = veh.mode_log[-1]
    assert land.mode is Mode.LAND and "critical" in land.reason  # at once, no Hold
    assert veh.mode_change_from_gcs(Mode.HOLD) == ACCEPTED  # the pilot takes over
    to_hold = veh.mode_log[-1]
    assert not veh.battery_failsafe_active
    client.fly(2.0)
    assert mode(veh) is Mode.HOLD and client.heartbeat_mode() is Mode.HOLD  # the failsafe does not take it back
    _drain_until(client, 0.01, lambda: mode(veh) is Mode.LAND, 15.0, "emergency")
    again = veh.mode_log[-1]
    assert "emergency" in again.reason and again.sim_s > to_hold.sim_s + 2.0
    client.fly(1.0)  # PX4's heartbeat is 1 Hz
    assert client.heartbeat_mode() is Mode.LAND
    client.fly_until(lambda: not veh.armed, 20.0, "landing and disarm")
    assert veh.setpoints[-1].sim_s > again.sim_s  # set-points flowed throughout
    assert _changes_since(veh, land) == [Mode.LAND, Mode.HOLD, Mode.LAND, Mode.HOLD]
