"""The commands the test vehicle answers, with PX4's COMMAND_ACK results.

Arm/disarm (force 21196), take-off (climbs at MPC_TKO_SPEED to MIS_TAKEOFF_ALT or param7, then Hold),
Land, Return, DO_SET_MODE (TEMPORARILY_REJECTED when refused), SET_MESSAGE_INTERVAL, REQUEST_MESSAGE
(HOME_POSITION DENIED until home is set), the legacy 520, DO_CHANGE_SPEED (accepted, ignored) and
DO_GRIPPER (an enabled gripper: ACCEPTED at once and moving for PD_GRIPPER_TO; PX4 first answers
IN_PROGRESS, which MAVSDK 4.1's gripper plugin reports as UNKNOWN). Unknown commands: UNSUPPORTED.
Commands addressed to another system or component are not for the autopilot and get no answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rtdpd.sim.vehicle import px4
from rtdpd.sim.vehicle.commander import FORCE_ARM_MAGIC
from rtdpd.sim.vehicle.link import mavlink
from rtdpd.sim.vehicle.px4 import Mode
from rtdpd.sim.vehicle.records import GripperCommand
from rtdpd.sim.vehicle.streams import DEFAULT_RATES_HZ

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.vehicle import TestVehicle


class Commands:
    """COMMAND_LONG / COMMAND_INT handling of one vehicle; answers on the link a command came on."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.v = vehicle
        self.gripper_done_sim = -math.inf

    def on_command(self, msg: Any, now: float) -> None:
        v = self.v
        if msg.target_system not in (0, v.system_id) or msg.target_component not in (0, 1):
            return
        cmd = msg.command
        handler: Callable[[Any], int | None] | None = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self.arm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            mavlink.MAV_CMD_NAV_LAND: self.land,
            mavlink.MAV_CMD_DO_SET_MODE: self.set_mode,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m: v.commander.mode_request(Mode.RTL),
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: lambda m: v.streams.set_interval(int(m.param1), m.param2),
            mavlink.MAV_CMD_REQUEST_MESSAGE: lambda m: self.request(int(m.param1)),
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda m: self.request(
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            mavlink.MAV_CMD_DO_GRIPPER: lambda m: self.gripper(m, now),
            mavlink.MAV_CMD_DO_CHANGE_SPEED: lambda m: px4.ACCEPTED,
        }.get(cmd)
        result = px4.UNSUPPORTED if handler is None else handler(msg)
        if result is not None:
            self.ack(msg, cmd, result)

    def ack(self, msg: Any, command: int, result: int, progress: int = 0) -> None:
        mav = self.v.link.mav
        ack = mav.command_ack_encode(command, result, progress, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.v.streams.send_reply(ack)

    def arm(self, msg: Any) -> int | None:
        return self.v.commander.arm_command(msg.param1, msg.param2 == FORCE_ARM_MAGIC)

    def takeoff(self, msg: Any) -> int:
        v = self.v
        if not v.armed:
            return px4.TEMPORARILY_REJECTED
        alt = float(v.params["MIS_TAKEOFF_ALT"].value)
        _, _, d = v._hex.ned_position()
        if math.isfinite(msg.param7):
            v._takeoff_alt_down = -(msg.param7 - v.home_ref.alt_m)
        else:
            v._takeoff_alt_down = d - alt
        v._target_ned = v.estimator.reported(v._hex.ned_position())
        v.commander.set_mode(Mode.TAKEOFF, "takeoff command", user=True)
        return px4.ACCEPTED

    def land(self, msg: Any) -> int:
        self.v.commander.set_mode(Mode.LAND, "land command", user=True)
        return px4.ACCEPTED

    def set_mode(self, msg: Any) -> int:
        if not int(msg.param1) & px4.MODE_FLAG_CUSTOM:
            return px4.UNSUPPORTED
        mode = Mode.from_command(int(msg.param2), int(msg.param3))
        if mode is None:
            self.v.streams.status("Unsupported mode", severity=4)
            return px4.TEMPORARILY_REJECTED
        return self.v.commander.mode_request(mode)

    def set_mode_message(self, mode: Mode) -> Any:
        """The MAV_CMD_DO_SET_MODE a ground station sends for ``mode`` (PX4's custom main/sub mode)."""
        main, sub = mode.value
        return self.v.link.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, float(px4.MODE_FLAG_CUSTOM), float(main), float(sub), 0, 0, 0, 0
        )

    def request(self, msg_id: int) -> int:
        """REQUEST_MESSAGE: the message at once on the link that asked."""
        v = self.v
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and not v.home_set:
            return px4.DENIED
        if msg_id != mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION and msg_id not in DEFAULT_RATES_HZ:
            return px4.UNSUPPORTED
        msg = v.streams.message(msg_id)
        if msg is not None:
            v.streams.send_reply(msg)
        return px4.ACCEPTED

    def gripper(self, msg: Any, now: float) -> int | None:
        """DO_GRIPPER: a release drops the payload from the dynamics, a grab on the ground hangs it on."""
        v = self.v
        if int(v.params["PD_GRIPPER_EN"].value) == 0:
            return None  # PX4 without a gripper configured stays silent
        extra = (msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if (
            int(msg.param1) not in range(0, 7)
            or msg.param2 not in (0.0, 1.0)
            or any(math.isfinite(x) and x != 0.0 for x in extra)
        ):
            return px4.DENIED
        grab = msg.param2 == 1.0
        v.gripper_commands.append(GripperCommand(now, v.sim_s, int(msg.param1), grab))
        v.gripper_grabbed = grab
        if not grab:
            v.drop_payload()  # as the pty EPM's release does: the payload is gone from the dynamics
        else:
            v.attach_payload()  # on the ground: the operator hung it on (in the air: grips nothing)
        self.gripper_done_sim = v.sim_s + float(v.params["PD_GRIPPER_TO"].value)
        return px4.ACCEPTED
