"""What the test vehicle sends when: PX4's MAVLink instances (one per link, each with its stream rates
and SET_MESSAGE_INTERVAL), HEARTBEAT, STATUSTEXT on every link, each telemetry message as of now, and
PX4's forwarding between links (:mod:`rtdpd.sim.vehicle.routing`).

Telemetry on the offboard link at PX4's rates (the GCS link at lower ones): SYS_STATUS (present
0x0220002D, healthy incl. accel, PREARM_CHECK once armable), GPS_RAW_INT, GLOBAL_POSITION_INT,
LOCAL_POSITION_NED, ATTITUDE, ALTITUDE, EXTENDED_SYS_STATE, HOME_POSITION (only once home is set),
ODOMETRY (with EKF2's reset counter), ESTIMATOR_STATUS, BATTERY_STATUS (current -1, as SITL, unless
configured to report the modelled current; charge_state from BAT_*_THR), WIND_COV when the vehicle
estimates its wind. A serial link slows every stream by PX4's rate multiplier so they fit its baud rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from rtdpd.sim.vehicle import px4
from rtdpd.sim.vehicle.battery import warning_level
from rtdpd.sim.vehicle.link import OfflineLink, SerialLink, UdpLink, VirtualPort, mavlink
from rtdpd.sim.vehicle.px4 import Mode
from rtdpd.sim.vehicle.routing import Routes

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.vehicle import TestVehicle

#: Default telemetry rates of PX4's onboard link (Hz), by message id.
DEFAULT_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
}
#: The GCS link's rates (Hz): about PX4's "normal" MAVLink mode, which QGroundControl gets on 14550.
GCS_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
}
HEARTBEAT_HZ = 1.0
#: WIND_COV's rate (Hz) when the vehicle reports its wind like a PX4 whose EKF2 estimates it.
WIND_COV_HZ = 2.0
POSITION_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink.MAVLINK_MSG_ID_ALTITUDE,
    mavlink.MAVLINK_MSG_ID_ODOMETRY,
)

Link = UdpLink | SerialLink | VirtualPort | OfflineLink
Vec3 = tuple[float, float, float]


@dataclass
class Port:
    """One MAVLink instance of the vehicle (PX4 runs one per link): its link, rates and send times."""

    name: str
    link: Link
    defaults_hz: dict[int, float]
    intervals: dict[int, float] = field(default_factory=dict)
    next_send: dict[int, float] = field(default_factory=dict)
    next_heartbeat: float = 0.0
    sizes: dict[int, int] = field(default_factory=dict)  # bytes on the wire, by message id
    rate_mult: float = 1.0

    def __post_init__(self) -> None:
        self.intervals = {k: 1.0 / v for k, v in self.defaults_hz.items()}

    def scale_rates(self) -> None:
        """PX4's rate multiplier on a link of limited bandwidth: every stream slowed in proportion so
        they fit (with PX4's margin), rather than the link shedding whichever message comes when full."""
        capacity = getattr(self.link, "bytes_per_s", None)
        if capacity is None:
            return
        wanted = sum(self.sizes.get(k, 0) / v for k, v in self.intervals.items() if math.isfinite(v))
        self.rate_mult = 1.0 if wanted <= 0 else min(1.0, 0.8 * capacity / wanted)


class Streams:
    """The vehicle's MAVLink instances: what is due on each, replies, broadcasts and forwarding.

    :attr:`reply` is the port the message being handled came from (PX4 answers on that link).
    """

    def __init__(self, vehicle: TestVehicle, ports: list[Port]) -> None:
        self.v = vehicle
        self.ports = ports
        self.reply = ports[0]
        self.routes = Routes()  # who was heard on which link, for forwarding
        self._builders: dict[int, Callable[[], Any]] = {
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink.MAVLINK_MSG_ID_WIND_COV: self._wind_cov,
            mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
        }

    # ------------------------------------------------------------------ what goes out when

    def send_due(self, now: float) -> None:
        """HEARTBEAT and every stream whose interval has passed by ``now``, on each port."""
        for port in self.ports:
            if now >= port.next_heartbeat:
                port.next_heartbeat = now + 1.0 / HEARTBEAT_HZ
                port.link.send(self.heartbeat())
                port.scale_rates()
            for msg_id, interval in port.intervals.items():
                if math.isinf(interval) or now < port.next_send.get(msg_id, 0.0):
                    continue
                port.next_send[msg_id] = now + interval / port.rate_mult
                msg = self.message(msg_id)
                if msg is not None:
                    if isinstance(port.link, SerialLink) and msg_id not in port.sizes:
                        port.sizes[msg_id] = len(msg.pack(port.link.mav))
                        port.scale_rates()
                    port.link.send(msg, stream=True)

    def send_reply(self, msg: Any) -> None:
        """``msg`` on the link the message being handled came from."""
        self.reply.link.send(msg)

    def broadcast(self, msg: Any) -> None:
        for port in self.ports:
            port.link.send(msg)

    def status(self, text: str, severity: int = 6) -> None:
        """A STATUSTEXT on every link (and in :attr:`TestVehicle.status_texts`)."""
        self.v.status_texts.append(text)
        self.broadcast(self.v.link.mav.statustext_encode(severity, text[:50].encode()))

    def forward(self, source: Port, msg: Any) -> None:
        """PX4's MAVLink forwarding: what is not addressed to this autopilot (1/1) goes to the other links."""
        if len(self.ports) < 2:
            return
        self.routes.heard(source.name, msg.get_srcSystem(), msg.get_srcComponent())
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if target == (self.v.system_id, 1):
            return
        buf = msg.get_msgbuf()
        for port in self.ports:
            if port is not source and self.routes.reaches(port.name, *target):  # PX4's component_was_seen
                port.link.send_raw(buf)

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on the replying port: 0 its default, < 0 off; PX4's result."""
        port = self.reply  # PX4 sets the rate of the link the command came on
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT or msg_id not in port.defaults_hz:
            return px4.FAILED
        if interval_us == 0:
            port.intervals[msg_id] = 1.0 / port.defaults_hz[msg_id]
        elif interval_us < 0:
            port.intervals[msg_id] = math.inf
        else:
            port.intervals[msg_id] = max(interval_us * 1e-6, 0.002)
        port.next_send[msg_id] = 0.0
        return px4.ACCEPTED

    # ------------------------------------------------------------------ each message as of now

    def heartbeat(self) -> Any:
        v = self.v
        base = v.mode.base_flags | (px4.MODE_FLAG_ARMED if v.armed else 0)
        if v.armed:
            failsafe = v._offboard.lost or v.commander.battery_fs.in_charge
            status = px4.STATE_CRITICAL if failsafe else px4.STATE_ACTIVE
        else:
            status = px4.STATE_STANDBY if v.healthy else px4.STATE_UNINIT
        return v.link.mav.heartbeat_encode(
            int(v.params["MAV_TYPE"].value), px4.MAV_AUTOPILOT_PX4, base, v.mode.custom_mode, status
        )

    def message(self, msg_id: int) -> Any:
        """Message ``msg_id`` as of now (None when there is nothing to report yet)."""
        v = self.v
        if not v.home_set and v.healthy:
            v.home_set = True
            self.status("home set")
        builder = self._builders.get(msg_id)
        if builder is not None:
            return builder()
        if msg_id in POSITION_MESSAGES:
            pos = v._telemetry_position()  # through the vehicle: a test may replace it
            if pos is None:
                return None
            return self._position_message(msg_id, pos, int(v.sim_s * 1000) & 0xFFFFFFFF)
        return None

    def _autopilot_version(self) -> Any:
        return self.v.link.mav.autopilot_version_encode(
            px4.CAPABILITIES, px4.FLIGHT_SW_VERSION, px4.FLIGHT_SW_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0x26AC, 0x0011, 0x5254_4450_0000_0001,
        )  # fmt: skip

    def _sys_status(self) -> Any:
        v = self.v
        health = px4.SENSORS_HEALTHY if v.healthy else px4.SENSORS_HEALTHY & ~(px4.SENSOR_GPS | px4.SENSOR_AHRS)
        if v.healthy and not v.faults.deny_arming and not v.commander.no_offboard_signal():
            health |= px4.PREARM_CHECK  # PX4: not armable in OFFBOARD without a set-point stream
        enabled = px4.SENSORS_PRESENT | px4.SENSOR_RC
        battery = v._battery
        current = int(battery.current_a * 100) if v.report_current else -1
        return v.link.mav.sys_status_encode(
            px4.SENSORS_PRESENT, enabled, health, 200, int(battery.voltage() * 1000), current,
            math.ceil(battery.soc * 100), 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def _battery_status(self) -> Any:
        v = self.v
        battery = v._battery
        volts = battery.voltage()
        cells = [int(volts / battery.cells * 1000)] * battery.cells + [65535] * (10 - battery.cells)
        current = int(battery.current_a * 100) if v.report_current else -1
        consumed = int(battery.used_mah) if v.report_current else 0
        charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_OK + int(warning_level(battery, v.params))  # OK .. EMERGENCY
        return v.link.mav.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, current,
            consumed, -1, round(battery.soc * 100), 0, charge_state,
        )  # fmt: skip

    def _attitude(self) -> Any:
        s = self.v._hex.s
        t_ms = int(self.v.sim_s * 1000) & 0xFFFFFFFF
        # The simulator's frame is x north / y west / z up: its roll is NED roll, its
        # pitch (positive accelerates north) is nose-down, its yaw is anticlockwise.
        return self.v.link.mav.attitude_encode(t_ms, s[6], -s[7], -s[8], s[9], -s[10], -s[11])

    def _extended_sys_state(self) -> Any:
        v = self.v
        if v.landed:
            landed = px4.LANDED_ON_GROUND
        elif v.mode is Mode.TAKEOFF:
            landed = px4.LANDED_TAKEOFF
        elif v.mode is Mode.LAND:
            landed = px4.LANDED_LANDING
        else:
            landed = px4.LANDED_IN_AIR
        return v.link.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)

    def _home_position(self) -> Any:
        if not self.v.home_set:
            return None
        r = self.v.home_ref
        return self.v.link.mav.home_position_encode(
            int(r.lat_deg * 1e7), int(r.lon_deg * 1e7), int(r.alt_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0,
        )  # fmt: skip

    def _wind_cov(self) -> Any:
        v = self.v
        if v.landed or not v.healthy:
            return None  # PX4's wind estimate exists in flight only
        h = v._hex
        _, wx, wy = h.env.at(h.s[2])  # x north, y west
        alt = v.cfg.environment.altitude_m + h.s[2]
        bn, be = v.faults.wind_bias_ne_mps
        return v.link.mav.wind_cov_encode(int(v.sim_s * 1e6), wx + bn, -wy + be, 0.0, 0.0, 0.0, alt, 0.0, 0.0)

    def _estimator_status(self) -> Any:
        v = self.v
        if not v.healthy:
            return None
        flags = v.estimator.flags(v.faults)
        return v.link.mav.estimator_status_encode(int(v.sim_s * 1e6), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.5, 0.8)

    def _position_message(self, msg_id: int, pos: Vec3, t_ms: int) -> Any:
        v = self.v
        mav = v.link.mav
        vn, ve, vd = v._hex.ned_velocity()
        lat, lon, alt = v.home_ref.to_global(*pos) if math.isfinite(pos[0]) else (math.nan, math.nan, math.nan)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(t_ms, pos[0], pos[1], pos[2], vn, ve, vd)
        if msg_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:  # PX4's: local NED, its velocity NED here, EKF2's reset counter
            nan21 = [math.nan] + [0.0] * 20
            return mav.odometry_encode(
                int(v.sim_s * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, pos[0], pos[1], pos[2],
                [1.0, 0.0, 0.0, 0.0], vn, ve, vd, 0.0, 0.0, 0.0, nan21, nan21, v.estimator.reset_counter,
                mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            )  # fmt: skip
        lat_e7 = int(lat * 1e7) if math.isfinite(lat) else 0x7FFFFFFF
        lon_e7 = int(lon * 1e7) if math.isfinite(lon) else 0x7FFFFFFF
        alt_mm = int(alt * 1000) if math.isfinite(alt) else 0
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            hdg = int((math.degrees(-v._hex.s[8]) % 360.0) * 100)
            return mav.global_position_int_encode(
                t_ms, lat_e7, lon_e7, alt_mm, int(-pos[2] * 1000), int(vn * 100), int(ve * 100), int(vd * 100), hdg
            )
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            speed = int(math.hypot(vn, ve) * 100)
            return mav.gps_raw_int_encode(int(v.sim_s * 1e6), 3, lat_e7, lon_e7, alt_mm, 80, 110, speed, 65535, 12)
        return mav.altitude_encode(
            int(v.sim_s * 1e6), alt, alt, -pos[2], -pos[2], -pos[2], math.nan
        )  # ALTITUDE: monotonic, amsl, local, relative, terrain, bottom clearance
