"""The test vehicle on its virtual port: no wire, no thread, stepped in simulated time."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from rtdpd import clock
from rtdpd.errors import VehicleLinkError
from rtdpd.paper import paper_config
from rtdpd.sim.vehicle import Mode, TestVehicle, VirtualPort
from rtdpd.sim.vehicle.link import mavlink
from rtdpd.sim.vehicle.px4 import ACCEPTED, MODE_FLAG_ARMED, MODE_FLAG_CUSTOM, TEMPORARILY_REJECTED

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

    def fly(self, seconds: float, until: str | None = None) -> None:
        """Step ``seconds`` of simulated time in 10 ms ticks, streaming the current set-point at 20 Hz;
        stop early once the vehicle is in mode ``until``."""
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
            if until is not None and self.vehicle.mode.name == until:
                return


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
    assert veh.mode is Mode.HOLD and -2.7 < veh.position_ned[2] < -2.3  # MIS_TAKEOFF_ALT 2.5 m
    takeoff_s = veh.sim_s
    assert 1.5 < takeoff_s - 1.5 < 5.0  # climbed at MPC_TKO_SPEED

    client.velocity = (2.0, 0.0, 0.0)
    client.fly(0.3)
    main, sub = Mode.OFFBOARD.value
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, float(MODE_FLAG_CUSTOM), float(main), float(sub)) == ACCEPTED
    client.fly(8.0)
    n, e, d = veh.position_ned
    assert veh.mode is Mode.OFFBOARD and 8.0 < n < 16.0 and abs(e) < 0.5 and abs(d + 2.5) < 0.5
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
    assert veh.mode is Mode.POSCTL  # ... nor the vehicle: offboard loss after COM_OF_LOSS_T (COM_OBL_RC_ACT 0)
    loss = veh.mode_log[-1]
    assert loss.reason.startswith("offboard loss")
    assert 0.95 <= loss.sim_s - cut_s < 1.1  # the last set-point came up to 50 ms before the cut
    client.fly(1.5)
    assert veh.mode is Mode.OFFBOARD  # set-points arrive again: PX4 goes back to OFFBOARD by itself
    assert veh.mode_log[-1].reason == "offboard setpoints resumed" and veh.mode_log[-1].sim_s >= cut_s + 3.0

    veh.port.faults.delay_s = 0.2  # latency: the ack comes 0.2 s after the command, both ways
    veh.port.deliver(veh.port.client.command_long_encode(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
    sent_s = veh.sim_s
    client.fly(0.5)
    assert veh.mode is Mode.LAND
    acks = [t for t, m in client.received if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_NAV_LAND]
    ack_s = acks[0]
    assert 0.39 < ack_s - sent_s < 0.45

    veh.port.faults.delay_s = 0.0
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
