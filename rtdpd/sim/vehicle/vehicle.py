"""A PX4-like MAVLink vehicle flying the 6-DOF simulator, for MAVSDK to connect to.

Models (PX4 v1.15, from its source and the behaviour in shared/notes):
- clocks: PX4's timers run on the simulated clock ``sim_s`` (``speed_factor`` x wall time), as SITL
  in lockstep: offboard loss after COM_OF_LOSS_T, OFFBOARD and arming refused without a set-point
  within COM_OF_LOSS_T, the COM_FAIL_ACT_T Hold, COM_DISARM_LAND, PD_GRIPPER_TO, the estimator
  warm-up. The link (faults, telemetry rates, HEARTBEAT) is real and runs on wall time. A starved
  loop slows the simulation down rather than jump ahead, so load cannot fake a set-point gap;
- identity: HEARTBEAT as PX4 (autopilot 12) with the MAV_TYPE parameter's type (by rotor count:
  quad 2, hexa 13, octo 14), PX4 custom main/sub
  modes and base-mode flags, system status STANDBY/ACTIVE/CRITICAL (CRITICAL in a failsafe);
  AUTOPILOT_VERSION (v1.15.4, capabilities 0xE8FF) on request;
- links as PX4 SITL runs them: the offboard link (UDP to the client's udpin port, or a serial port on a
  pseudo-terminal at a baud rate, see :class:`SerialLink`) and optionally a GCS link (UDP, as PX4's
  14550), each with its own stream rates, SET_MESSAGE_INTERVAL and replies; HEARTBEAT and STATUSTEXT on
  all; commands from any link are honoured; with MAVLink forwarding (PX4's ``-f``, MAV_HB_FORW_EN 1) a
  message one link receives that is not addressed to the autopilot (1/1) goes out on the others
  (one addressed to a component only where that component was heard: :mod:`.routing`);
- telemetry on the offboard link at PX4's rates (the GCS link at lower ones), each settable with SET_MESSAGE_INTERVAL:
  SYS_STATUS (present 0x0220002D, healthy incl. accel, PREARM_CHECK once armable),
  GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE, ALTITUDE,
  EXTENDED_SYS_STATE, HOME_POSITION (only once home is set), ODOMETRY (with EKF2's reset counter),
  ESTIMATOR_STATUS (flags; see :mod:`rtdpd.sim.vehicle.estimator`), BATTERY_STATUS (current -1,
  as SITL, unless configured to report the modelled current; charge_state from BAT_*_THR);
- an estimator warm-up: no position, no home and not armable until it has passed;
- parameters with PX4's defaults and bytewise INT32 encoding (PARAM_REQUEST_LIST/READ/SET,
  silent on unknown names or wrong types, as PX4);
- commands with PX4's COMMAND_ACK results: arm/disarm (force 21196), takeoff (climbs at
  MPC_TKO_SPEED to MIS_TAKEOFF_ALT or param7, then Hold), land (MPC_LAND_SPEED, disarms
  COM_DISARM_LAND after touchdown), DO_SET_MODE (TEMPORARILY_REJECTED when refused),
  SET_MESSAGE_INTERVAL, REQUEST_MESSAGE (HOME_POSITION DENIED until home is set), the
  legacy 520, DO_GRIPPER (an enabled gripper; ACCEPTED at once and moving for PD_GRIPPER_TO:
  PX4 first answers IN_PROGRESS, which MAVSDK 4.1's gripper plugin reports as UNKNOWN);
- offboard: SET_POSITION_TARGET_LOCAL_NED velocity, position and position+velocity set-points;
  loss after COM_OF_LOSS_T switches to COM_OBL_RC_ACT (Position/Altitude/Manual hold position
  here, as PX4 without RC ends up doing; Return, Land, Hold, Terminate, Disarm); set-points
  that resume after such a loss put the vehicle back in OFFBOARD by itself, never after a
  user's mode change (a command, or :meth:`TestVehicle.mode_change_from_gcs` as a ground
  station's DO_SET_MODE) nor during a battery failsafe;
- flight control: PX4 v1.15's position, velocity and attitude loops (:mod:`rtdpd.sim.px4_control`)
  with the MPC_* / MC_* parameters, which a PARAM_SET changes at once; OFFBOARD set-points go
  to them unsmoothed, as in PX4's source (no drag feed-forward: the vehicle answers late and
  short, and its integrator unwinds slowly after a stop, as recorded on SIH); the velocity
  integrator is cleared on the ground;
- battery failsafe (commander/failsafe/failsafe.cpp, framework.cpp): warnings below BAT_LOW_THR,
  BAT_CRIT_THR, BAT_EMERGEN_THR as STATUSTEXT (PX4 sends them as events); while armed and in the
  air, COM_LOW_BAT_ACT's action at critical/emergency (2 Land; 3 Return then Land; 1 Return),
  first COM_FAIL_ACT_T in Hold unless already in a failsafe, none for a level already present at
  arming; the action stays (set-points do not bring OFFBOARD back) until a user's mode change
  takes over, which a worse level overrides again.

Not modelled: the auto modes' trajectory generator (MPC_ACC_HOR, MPC_JERK_AUTO: Hold, Land,
take-off and Return are position control on plain set-points, so Hold entered at speed brakes
harder than PX4's), RC and manual modes (they only hold position), missions, geofence, RTL's
climb (Return flies home level, then Land, reported as LAND), the 12° ground tilt limit and
spool-up, COM_DISARM_PRFLT auto-disarm, the battery's remaining-flight-time failsafe, sensors
and EKF innovations, MAVLink FTP and the events protocol, signing, RADIO_STATUS flow control (a
serial link slows its streams by PX4's rate multiplier and sheds bursts, see :class:`SerialLink`).
"""

from __future__ import annotations

import dataclasses
import math
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rtdpd import clock
from rtdpd.config import Config
from rtdpd.errors import InvalidArgument, VehicleLinkError
from rtdpd.physics.atmosphere import G0
from rtdpd.physics.geo import GeoReference
from rtdpd.sim.multirotor import Environment6Dof, Multirotor, MultirotorParams
from rtdpd.sim.px4_control import Px4Control, Px4Gains
from rtdpd.sim.vehicle import px4
from rtdpd.sim.vehicle.estimator import EstimatorModel
from rtdpd.sim.vehicle.link import (
    MessageSink,
    OfflineLink,
    SerialEndpoint,
    SerialLink,
    UdpLink,
    VirtualPort,
    mavlink,
    parse_serial_address,
)
from rtdpd.sim.vehicle.px4 import BatteryWarning, Mode
from rtdpd.sim.vehicle.routing import Routes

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
_POSITION_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink.MAVLINK_MSG_ID_ALTITUDE,
    mavlink.MAVLINK_MSG_ID_ODOMETRY,
)
_TYPE_MASK_VELOCITY = 0x09C7  # MAVSDK set_velocity_ned
_TYPE_MASK_POSITION_VELOCITY = 0x09C0  # MAVSDK set_position_velocity_ned
_IGNORE_POSITION = 0x0007
_IGNORE_VELOCITY = 0x0038
#: Most simulated time one loop iteration may advance: a thread starved on a loaded machine slows the
#: simulation down (as lockstep SITL does) instead of jumping, which would fake a gap in the set-points.
_MAX_CATCH_UP_S = 0.1
#: STATUSTEXT severity and PX4's advice for each battery warning level (commander/failsafe/framework.cpp).
_BATTERY_WARNING_TEXT = {
    BatteryWarning.LOW: (mavlink.MAV_SEVERITY_WARNING, "return advised"),
    BatteryWarning.CRITICAL: (mavlink.MAV_SEVERITY_CRITICAL, "land now"),
    BatteryWarning.EMERGENCY: (mavlink.MAV_SEVERITY_EMERGENCY, "land immediately"),
}


@dataclass(frozen=True)
class ModeChange:
    """One entry of :attr:`TestVehicle.mode_log`: when (monotonic wall time and simulated time), to what, why."""

    wall_s: float
    sim_s: float
    mode: Mode
    reason: str


@dataclass(frozen=True)
class GripperCommand:
    """One accepted MAV_CMD_DO_GRIPPER (monotonic wall time, sim time, instance 0..6, grab or release)."""

    wall_s: float
    sim_s: float
    instance: int
    grab: bool


@dataclass(frozen=True)
class ReceivedSetpoint:
    """One SET_POSITION_TARGET_LOCAL_NED as it arrived (monotonic wall time, sim time)."""

    wall_s: float
    sim_s: float
    type_mask: int
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    yaw_rad: float


@dataclass
class VehicleFaults:
    """Switchable faults of the vehicle itself (link faults live on :attr:`TestVehicle.link`)."""

    freeze_position: bool = False
    corrupt_position: str | None = None  # "nan" or "jump"
    jump_m: float = 500.0  # how far north "jump" moves the reported position
    refuse_offboard: bool = False
    deny_arming: bool = False
    ignore_setpoints: bool = False
    battery_drain_per_s: float = 0.0  # extra state of charge lost per simulated second (0..1)
    # The position estimate's faults (rtdpd.sim.vehicle.estimator; PX4 flies the estimate):
    position_drift_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # reported position walks (NED)
    position_step_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ... or steps by this ...
    position_step_every_s: float = 0.0  # ... this often (simulated s)
    estimator_flags: int | None = None  # ESTIMATOR_STATUS flags instead of a healthy EKF2's
    max_thrust_fraction: float = 1.0  # each rotor gives at most this share of its full thrust (a sagging pack)
    wind_bias_ne_mps: tuple[float, float] = (0.0, 0.0)  # added to WIND_COV (EKF2 drag fusion mis-tuned)


@dataclass
class _Battery:
    cells: int
    capacity_mah: float
    soc: float = 1.0
    used_mah: float = 0.0
    current_a: float = 0.0

    def voltage(self) -> float:
        cell = 3.5 + 0.7 * max(0.0, min(1.0, self.soc))  # 4.2 V full, 3.5 V empty
        return self.cells * cell - 0.015 * self.current_a

    def draw(self, power_w: float, dt: float, extra_soc_per_s: float) -> None:
        v = max(self.voltage(), 1.0)
        self.current_a = power_w / v
        used = self.current_a * dt / 3.6  # mAh
        self.used_mah += used
        self.soc = max(0.0, self.soc - used / self.capacity_mah - extra_soc_per_s * dt)


Link = UdpLink | SerialLink | VirtualPort | OfflineLink


@dataclass
class _Port:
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


@dataclass
class _OffboardState:
    last_setpoint_sim: float = -math.inf
    setpoint: ReceivedSetpoint | None = None
    lost: bool = False  # in the offboard-loss fallback, intending to return to OFFBOARD


@dataclass
class _BatteryFailsafe:
    """PX4's battery failsafe (commander/failsafe): warnings latched per level, COM_LOW_BAT_ACT's action."""

    warned: BatteryWarning = BatteryWarning.NONE  # worst level announced since arming
    handled: BatteryWarning = BatteryWarning.NONE  # worst level acted on (or present at arming: no action)
    action: Mode | None = None  # RTL or LAND while the failsafe flies the vehicle
    delayed: Mode | None = None  # the action waiting for the COM_FAIL_ACT_T Hold to end
    hold_until_s: float = math.inf  # sim time that Hold ends

    @property
    def in_charge(self) -> bool:
        return self.action is not None or self.delayed is not None

    def stand_down(self) -> None:
        """A user's mode change takes over (PX4 allows it by mode switch); a worse level acts again."""
        self.action, self.delayed, self.hold_until_s = None, None, math.inf


class TestVehicle:
    """A simulated PX4 on its links; :meth:`start` runs it in a background thread.

    ``address``: the offboard link, UDP ``HOST:PORT`` of the client's udpin (or ``serial:PATH:BAUD``);
    ``serial``: the offboard link on a pseudo-terminal instead; ``gcs_address``: a GCS link beside it
    (UDP, as PX4's 14550). :attr:`link` is the offboard link, :attr:`gcs_link` the GCS one.
    """

    __test__ = False  # not a pytest test class

    def __init__(
        self,
        cfg: Config,
        address: str | None = "127.0.0.1:14540",
        *,
        gcs_address: str | None = None,
        serial: SerialEndpoint | None = None,
        speed_factor: float = 1.0,
        warmup_s: float | None = None,
        report_current: bool | None = None,
        seed: int = 0,
        record_track: bool = False,
        headwind_mps: float | None = None,
        wind_estimate: bool = False,
        system_id: int = 1,
        virtual: bool = False,
        on_message: MessageSink | None = None,
    ) -> None:
        """``headwind_mps`` replaces ``environment.wind_speed_mps`` for this vehicle alone (the
        wind near the ground, from ``wind_from_deg``; negative: from the opposite side), so
        the daemon's config can know a different wind than the one flown in. With
        ``wind_estimate`` it sends WIND_COV in flight, as a PX4 whose EKF2 estimates the wind
        (drag or airspeed fusion) does: here the true air velocity at its height.

        ``virtual``: the offboard link is a :class:`VirtualPort` (no wire; ``address`` and ``serial``
        are ignored) whose messages go to ``on_message`` or its queue; step it with :meth:`step_to`."""
        if not (math.isfinite(speed_factor) and 0.1 <= speed_factor <= 50.0):
            raise InvalidArgument(f"speed factor must be within [0.1, 50], got {speed_factor!r}")
        vc = cfg.vehicle
        self.cfg = cfg
        self.system_id = system_id  # MAV_SYS_ID: a second vehicle on the same link has another
        self.speed_factor = speed_factor
        self.warmup_s = vc.warmup_s if warmup_s is None else warmup_s
        self.report_current = vc.report_current if report_current is None else report_current
        if serial is None and address is not None and address.startswith("serial:"):
            serial = parse_serial_address(address)
        self.link: Link
        if virtual:
            self.link = VirtualPort(system_id, seed=seed, on_message=on_message)
        elif serial is not None:
            self.link = SerialLink(serial, system_id, seed=seed)
        else:
            self.link = OfflineLink() if address is None else UdpLink(address, system_id, seed=seed)
        self.gcs_link: UdpLink | None = None
        rates = DEFAULT_RATES_HZ | ({mavlink.MAVLINK_MSG_ID_WIND_COV: WIND_COV_HZ} if wind_estimate else {})
        self._ports = [_Port("offboard", self.link, rates)]
        if gcs_address is not None:
            try:
                self.gcs_link = UdpLink(gcs_address, seed=seed + 1)
            except VehicleLinkError:
                self.link.close()
                raise
            self._ports.append(_Port("gcs", self.gcs_link, GCS_RATES_HZ))
        self._reply = self._ports[0]  # the port the message being handled came from
        self._routes = Routes()  # who was heard on which link, for forwarding (rtdpd.sim.vehicle.routing)
        self.faults = VehicleFaults()
        self.estimator = EstimatorModel()  # the position estimate PX4 reports and flies
        self.params = px4.default_params(cfg.px4)
        self.params["MAV_TYPE"].value = px4.MAV_TYPE_BY_ROTORS[cfg.airframe.rotor_count]
        self.home_ref = GeoReference(vc.home_lat_deg, vc.home_lon_deg, cfg.environment.altitude_m)
        air = Environment6Dof(cfg, headwind_mps)
        self._hex = Multirotor(MultirotorParams.from_config(cfg), air, cfg.sim.dt_s, 2 * cfg.sim.dt_s)
        self._hex.omega2 = [0.0] * self._hex.rotor_count
        hp = self._hex.p
        self._ctrl = Px4Control(self._gains(), hp.mass_kg, hp.max_total_thrust_n, (hp.ix, hp.iy, hp.iz))
        self._battery = _Battery(vc.battery_cells, vc.battery_capacity_mah)
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        # Flight state.
        self.mode = Mode.HOLD
        #: PX4's UserModeIntention: the last mode a user chose that does not prevent arming is
        #: the mode PX4 shows once disarmed (OFFBOARD after an offboard mission ended by Land).
        self.mode_after_disarm = Mode.HOLD
        self.armed = False
        self.landed = True
        self.sim_s = 0.0
        self.home_set = False
        self.gripper_grabbed: bool | None = None
        self.gripper_commands: list[GripperCommand] = []
        self.setpoints: list[ReceivedSetpoint] = []
        self.mode_log: list[ModeChange] = []
        self.status_texts: list[str] = []
        self._target_ned = (0.0, 0.0, 0.0)
        self._takeoff_alt_down = 0.0
        self._landed_since: float | None = None
        self._offboard = _OffboardState()
        self._battery_fs = _BatteryFailsafe()
        self._gripper_done_sim = -math.inf
        self._last_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._energy_j = 0.0
        self._boot_wall = clock.now()
        self._steps = 0
        #: (sim s, north, east, down, v north, v east, v down, mode) every control period, when recording.
        self.track: list[tuple[float, float, float, float, float, float, float, str]] | None = (
            [] if record_track else None
        )

    # ------------------------------------------------------------------ lifecycle

    @classmethod
    def virtual(cls, cfg: Config, *, on_message: MessageSink | None = None, **kwargs: Any) -> TestVehicle:
        """A vehicle on a :class:`VirtualPort` (no wire, no thread), stepped by :meth:`step_to`; every
        keyword of the constructor but ``address``/``serial`` applies."""
        return cls(cfg, None, virtual=True, on_message=on_message, **kwargs)

    @property
    def port(self) -> VirtualPort:
        """The virtual offboard port (:meth:`VirtualPort.deliver`, :meth:`VirtualPort.drain`)."""
        if not isinstance(self.link, VirtualPort):
            raise VehicleLinkError("this test vehicle has a wire: only a virtual one has a port to deliver to")
        return self.link

    def sim_clock(self) -> float:
        """The vehicle's simulated seconds, as a clock to install (``clock.installed(vehicle.sim_clock)``)
        so that its streams, link faults and stamps run on simulated time while it is stepped."""
        return self.sim_s

    def step_to(self, sim_s: float) -> None:
        """Run the vehicle without its thread up to ``sim_s`` of simulated time, one physics step at a
        time: what arrived is handled, control (the commander's failsafes, PX4's loops) and physics
        advance, and the streams that are due by :func:`rtdpd.clock.now` go out (so a clock that does
        not move during the call sends each stream at most once). Called with the current ``sim_s``, it
        only handles what arrived and sends what is due (acks go out at once)."""
        if self._thread is not None:
            raise VehicleLinkError("the test vehicle runs on its own thread: stop it before stepping it")
        if not math.isfinite(sim_s):
            raise InvalidArgument(f"simulated time must be finite, got {sim_s!r}")
        last_step = math.floor(sim_s / self.cfg.sim.dt_s + 1e-6)  # step_to(k * dt) reaches k * dt exactly
        while True:
            self._receive_all(clock.now())
            with self._lock:
                if self._steps < last_step:
                    self._one_step()
                self._send_due(clock.now())
            if self._steps >= last_step:
                return

    def start(self) -> TestVehicle:
        if self._thread is not None:
            raise VehicleLinkError("the test vehicle is already running")
        self._running.set()
        self._boot_wall = clock.now()
        self._thread = threading.Thread(target=self._run, name="rtdpd-test-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for port in self._ports:
            port.link.close()

    def __enter__(self) -> TestVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ what tests read

    @property
    def position_ned(self) -> tuple[float, float, float]:
        with self._lock:
            return self._hex.ned_position()

    @property
    def velocity_ned(self) -> tuple[float, float, float]:
        with self._lock:
            return self._hex.ned_velocity()

    @property
    def healthy(self) -> bool:
        return self.sim_s >= self.warmup_s

    @property
    def carries_payload(self) -> bool:
        """The payload's mass or drag is still in the dynamics (until a release drops it)."""
        hp = self._hex.p
        return hp.mass_kg > self.cfg.airframe.mass_kg or hp.payload_cd_area > 0.0

    @property
    def battery_remaining(self) -> float:
        """State of charge, 0..1 (BATTERY_STATUS reports it in percent)."""
        return self._battery.soc

    @property
    def battery_warning(self) -> BatteryWarning:
        """PX4's battery warning level for the current charge and BAT_*_THR."""
        with self._lock:
            return self._battery_level()

    @property
    def battery_failsafe_active(self) -> bool:
        """True while PX4's battery failsafe flies the vehicle (its Hold delay, Return or Land)."""
        return self._battery_fs.in_charge

    def setpoints_since(self, wall_s: float) -> list[ReceivedSetpoint]:
        with self._lock:
            return [s for s in self.setpoints if s.wall_s >= wall_s]

    def drop_link(self, seconds: float) -> None:
        """Nothing passes either way on the offboard link for ``seconds`` of :func:`rtdpd.clock.now`
        (wall time on a real link; a virtual one's caller may run a simulated clock)."""
        self.link.faults.down_until = clock.now() + seconds

    def unplug(self) -> None:
        """The serial port vanishes, as a USB cable pulled mid-flight: the vehicle flies on, alone
        (a virtual port passes nothing until :meth:`replug`)."""
        if isinstance(self.link, VirtualPort):
            self.link.unplug()
            return
        if not isinstance(self.link, SerialLink):
            raise VehicleLinkError("only a serial link can be unplugged; use drop_link for UDP")
        self.link.unplug()

    def replug(self) -> None:
        """The port comes back under the same name (a new pty, as a re-enumerated USB device)."""
        old = self.link
        if isinstance(old, VirtualPort) and old.unplugged:
            old.replug()
            return
        if not isinstance(old, SerialLink) or not old.unplugged:
            raise VehicleLinkError("replug needs an unplugged serial link")
        with self._lock:
            self.link = SerialLink(old.endpoint)
            self._ports[0].link = self.link

    @property
    def payload_attached(self) -> bool:
        """Whether the 6-DOF vehicle still carries the payload's mass and drag."""
        with self._lock:
            return self._hex.p.payload_cd_area > 0.0 or self._hex.p.mass_kg > self.cfg.airframe.mass_kg

    def drop_payload(self) -> None:
        """The payload falls away (the EPM let go): its mass and drag leave the dynamics at once;
        PX4's hover-thrust estimator (MPC_USE_HTE) is taken as converged on the new mass."""
        with self._lock:
            hp = dataclasses.replace(self._hex.p, mass_kg=self.cfg.airframe.mass_kg, payload_cd_area=0.0)
            self._hex.set_params(hp)
            self._ctrl.mass_kg = hp.mass_kg

    def attach_payload(self) -> bool:
        """A grab on the ground: the configuration's payload (its mass and drag) is back in the
        dynamics, as when the operator hangs it on and the EPM grips. In the air a grab grips
        nothing. Returns whether the vehicle now carries it (False too without a payload configured)."""
        with self._lock:
            if self.landed:
                full = MultirotorParams.from_config(self.cfg)
                hp = dataclasses.replace(self._hex.p, mass_kg=full.mass_kg, payload_cd_area=full.payload_cd_area)
                self._hex.set_params(hp)
                self._ctrl.mass_kg = hp.mass_kg
            return self.payload_attached

    def mode_change_from_gcs(self, mode: Mode) -> int:
        """A ground station's (or pilot's) MAV_CMD_DO_SET_MODE to ``mode``, taken through the same handler as
        one on the wire: a user's mode change, so set-points that keep arriving do not bring OFFBOARD back.

        Returns PX4's MAV_RESULT; the COMMAND_ACK would go to the ground station, so none is sent here.
        """
        if not isinstance(mode, Mode):
            raise InvalidArgument(f"mode must be a Mode, got {mode!r}")
        main, sub = mode.value
        msg = self.link.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, float(px4.MODE_FLAG_CUSTOM), float(main), float(sub), 0, 0, 0, 0
        )
        with self._lock:
            return self._cmd_set_mode(msg)

    # ------------------------------------------------------------------ the loop

    def _receive_all(self, now: float) -> None:
        """Handle what every port received, answering on the port each message came from."""
        for port in self._ports:
            for msg in port.link.receive():
                with self._lock:
                    self._forward(port, msg)
                    self._reply = port
                    self._handle(msg, now)
                    self._reply = self._ports[0]

    def _run(self) -> None:
        wall0 = clock.now()
        while self._running.is_set():
            now = clock.now()
            self._receive_all(now)
            target = (now - wall0) * self.speed_factor
            if target - self.sim_s > _MAX_CATCH_UP_S:
                wall0 += (target - self.sim_s - _MAX_CATCH_UP_S) / self.speed_factor
                target = self.sim_s + _MAX_CATCH_UP_S
            with self._lock:
                self._step_to(target)
                self._send_due(now)
            time.sleep(0.002)

    def _step_to(self, target_sim_s: float) -> None:
        """Control and physics, step by step, up to ``target_sim_s`` of simulated time."""
        while self.sim_s + self.cfg.sim.dt_s <= target_sim_s:
            self._one_step()

    def _one_step(self) -> None:
        """One physics step, preceded by a control period when one is due."""
        dt = self.cfg.sim.dt_s
        ctrl_every = max(1, round(1.0 / (self.cfg.sim.control_rate_hz * dt)))
        if self._steps % ctrl_every == 0:
            self._control(ctrl_every * dt)
            if self.track is not None:
                n, e, d = self._hex.ned_position()
                vn, ve, vd = self._hex.ned_velocity()
                self.track.append((self.sim_s, n, e, d, vn, ve, vd, self.mode.name))
        self._physics_step(dt, self._steps)
        self._steps += 1
        self.sim_s = self._steps * dt

    # ------------------------------------------------------------------ offline (replays)

    def hover(self, position_ned_m: tuple[float, float, float], mode: Mode = Mode.OFFBOARD) -> None:
        """Put an offline vehicle armed and hovering at a point, in ``mode`` (PX4 after take-off)."""
        h = self._hex
        n, e, d = position_ned_m
        h.s = [n, -e, -d] + [0.0] * 9
        h.omega2 = [h.p.mass_kg * G0 / (len(h.omega2) * h.p.k_b)] * len(h.omega2)
        h._constants = None
        self._ctrl.reset()
        self.armed, self.landed, self.home_set = True, False, True
        self._target_ned = (n, e, d)
        self.mode = mode

    def offboard(
        self,
        velocity_ned_mps: tuple[float, float, float],
        position_ned_m: tuple[float, float, float] | None = None,
        yaw_rad: float = 0.0,
    ) -> None:
        """A set-point as MAVSDK's set_velocity_ned (or set_position_velocity_ned with a position) sends it."""
        mask = _TYPE_MASK_VELOCITY if position_ned_m is None else _TYPE_MASK_POSITION_VELOCITY
        pos = position_ned_m or (0.0, 0.0, 0.0)
        sp = ReceivedSetpoint(clock.now(), self.sim_s, mask, pos, velocity_ned_mps, yaw_rad)
        self._offboard.setpoint = sp
        self._offboard.last_setpoint_sim = self.sim_s

    def advance(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time now: a virtual vehicle as :meth:`step_to` (messages and
        streams too); an offline one (a replay) only its control and physics, with no clock."""
        if isinstance(self.link, VirtualPort):
            self.step_to(self.sim_s + seconds)
            return
        with self._lock:
            self._step_to(self.sim_s + seconds)

    def _physics_step(self, dt: float, steps: int) -> None:
        h = self._hex
        h.cap_thrust(self.faults.max_thrust_fraction)
        if not self.armed:
            h.omega2 = [0.0] * h.rotor_count
            h._constants = None
        elif steps % 2 == 0:
            self._ctrl.attitude(h, 2 * dt)
        if self.landed and (not self.armed or self._thrust_below_weight()):
            self._rest_on_ground()
            return
        h.step()
        if h.s[2] <= 0.0 and h.s[5] <= 0.0:
            self._rest_on_ground()
        else:
            self.landed = False
            self._landed_since = None

    def _thrust_below_weight(self) -> bool:
        return self._ctrl.collective_n < 1.02 * self._hex.p.mass_kg * G0

    def _rest_on_ground(self) -> None:
        s = self._hex.s
        s[2] = 0.0
        for i in (3, 4, 5, 6, 7, 9, 10, 11):
            s[i] = 0.0
        if not self.landed:
            self.landed = True
            self._landed_since = self.sim_s

    # ------------------------------------------------------------------ flight modes

    def _set_mode(self, mode: Mode, reason: str, *, user: bool = False) -> None:
        """Switch the navigation state; ``user`` marks a user's intent (a command), which ends both the wish
        to return to OFFBOARD after an offboard loss and a battery failsafe's hold on the vehicle."""
        if user:
            self._offboard.lost = False
            self._battery_fs.stand_down()
            if mode not in px4.PREVENTS_ARMING:
                self.mode_after_disarm = mode
        if mode is self.mode:
            return
        n, e, d = self.estimator.reported(self._hex.ned_position())
        if mode in (Mode.HOLD, Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED, Mode.LAND):
            self._target_ned = (n, e, d)
        self.mode = mode
        self.mode_log.append(ModeChange(clock.now(), self.sim_s, mode, reason))
        self._status(f"mode {mode.name}: {reason}")

    def _status(self, text: str, severity: int = 6) -> None:
        self.status_texts.append(text)
        self._broadcast(self.link.mav.statustext_encode(severity, text[:50].encode()))

    def _broadcast(self, msg: Any) -> None:
        for port in self._ports:
            port.link.send(msg)

    def _forward(self, source: _Port, msg: Any) -> None:
        """PX4's MAVLink forwarding: what is not addressed to this autopilot (1/1) goes to the other links."""
        if len(self._ports) < 2:
            return
        self._routes.heard(source.name, msg.get_srcSystem(), msg.get_srcComponent())
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if target == (self.system_id, 1):
            return
        buf = msg.get_msgbuf()
        for port in self._ports:
            if port is not source and self._routes.reaches(port.name, *target):  # PX4's component_was_seen
                port.link.send_raw(buf)

    def _control(self, dt: float) -> None:
        """One control period; PX4's timers (offboard loss, Hold delay, auto-disarm) all run on ``sim_s``."""
        h = self._hex
        p = self.params
        power = h.electrical_power_w() if self.armed else 0.0
        self._energy_j += power * dt
        self._battery.draw(power, dt, self.faults.battery_drain_per_s)
        self.estimator.update(self.sim_s, dt, self.faults)
        if not self.armed:
            return
        self._battery_failsafe()
        since_setpoint = self.sim_s - self._offboard.last_setpoint_sim
        if self.mode is Mode.OFFBOARD and since_setpoint > float(p["COM_OF_LOSS_T"].value):
            self._offboard_lost()
        n, e, d = h.ned_position()
        nan = math.nan
        if self.landed:
            self._ctrl.reset()  # PX4 clears the velocity integrator on the ground
        if self.mode is Mode.OFFBOARD and self._offboard.setpoint is not None:
            pos_sp, vel_sp = self._offboard_setpoint()
            self._fly(pos_sp, vel_sp, dt)
        elif self.mode is Mode.TAKEOFF:
            tn, te, _ = self._target_ned
            if d > self._takeoff_alt_down + 0.05:
                self._fly((tn, te, nan), (nan, nan, -float(p["MPC_TKO_SPEED"].value)), dt)
            else:
                self._fly((tn, te, self._takeoff_alt_down), (nan, nan, nan), dt)
            if d <= self._takeoff_alt_down + 0.1:
                self._set_mode(Mode.HOLD, "takeoff altitude reached")
        elif self.mode is Mode.LAND:
            tn, te, _ = self._target_ned
            self._fly((tn, te, nan), (nan, nan, self._land_speed(-d)), dt)
            since = self._landed_since
            if self.landed and since is not None and self.sim_s - since >= float(p["COM_DISARM_LAND"].value):
                self._disarm("landed")
        elif self.mode is Mode.RTL:
            # Home at MPC_XY_CRUISE, level (Return's climb is not modelled).
            dist = math.hypot(n, e)
            speed = min(float(p["MPC_XY_CRUISE"].value), float(p["MPC_XY_P"].value) * dist)
            vn, ve = (-n / dist * speed, -e / dist * speed) if dist > 1e-6 else (0.0, 0.0)
            self._fly((nan, nan, self._target_ned[2]), (vn, ve, nan), dt)
            if dist < 0.5:
                self._set_mode(Mode.LAND, "home reached")
        elif self.mode is Mode.TERMINATION:
            self._disarm("flight termination")
        else:  # HOLD, POSCTL and the other position-holding states
            self._fly(self._target_ned, (nan, nan, nan), dt)

    def _fly(self, pos_sp: tuple[float, float, float], vel_sp: tuple[float, float, float], dt: float) -> None:
        sp = self._offboard.setpoint
        yaw = sp.yaw_rad if self.mode is Mode.OFFBOARD and sp is not None else 0.0
        pos_sp = self.estimator.to_true(pos_sp)  # position set-points are in the estimate's frame
        self._ctrl.update(self._hex, pos_sp, vel_sp, yaw if math.isfinite(yaw) else 0.0, dt)

    def _gains(self) -> Px4Gains:
        return Px4Gains.from_params(_ParamView(self.params))

    def _land_speed(self, height_m: float) -> float:
        """PX4's descent: MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2."""
        p = self.params
        fast, slow = float(p["MPC_Z_VEL_MAX_DN"].value), float(p["MPC_LAND_SPEED"].value)
        hi, lo = float(p["MPC_LAND_ALT1"].value), float(p["MPC_LAND_ALT2"].value)
        if height_m >= hi:
            return fast
        if height_m <= lo:
            return slow
        return slow + (fast - slow) * (height_m - lo) / (hi - lo)

    def _offboard_setpoint(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position, velocity) of the newest SET_POSITION_TARGET_LOCAL_NED as PX4's trajectory set-point:
        NaN where the type mask ignores a field (PX4's position control then leaves it to the other)."""
        sp = self._offboard.setpoint
        assert sp is not None
        nan3 = (math.nan, math.nan, math.nan)
        pos = nan3 if sp.type_mask & _IGNORE_POSITION else sp.position_ned_m
        vel = nan3 if sp.type_mask & _IGNORE_VELOCITY else sp.velocity_ned_mps
        if all(not math.isfinite(x) for x in pos + vel):
            vel = (0.0, 0.0, 0.0)
        return pos, vel

    def _offboard_lost(self) -> None:
        action = int(self.params["COM_OBL_RC_ACT"].value)
        self._status("Failsafe activated: no offboard", severity=4)
        self._offboard.lost = True
        if action == 7:
            self._disarm("offboard loss: disarm")
            return
        self._set_mode(px4.OFFBOARD_LOSS_ACTION.get(action, Mode.POSCTL), f"offboard loss, COM_OBL_RC_ACT={action}")

    def _battery_level(self) -> BatteryWarning:
        p = self.params
        return px4.battery_warning(
            self._battery.soc,
            float(p["BAT_LOW_THR"].value),
            float(p["BAT_CRIT_THR"].value),
            float(p["BAT_EMERGEN_THR"].value),
        )

    def _battery_failsafe(self) -> None:
        """PX4's battery failsafe, while armed: a warning at each new level; at critical and emergency the
        COM_LOW_BAT_ACT action, once in the air, after COM_FAIL_ACT_T in Hold unless already in a failsafe.

        As PX4's framework: no action for a level already present at arming; the action lasts (the charge
        does not come back), so set-points that continue never return the vehicle to OFFBOARD; a user's mode
        change takes over until a worse level; no new Return while already returning or landing.
        """
        fs, p = self._battery_fs, self.params
        if fs.delayed is not None and self.sim_s >= fs.hold_until_s:
            mode, fs.delayed, fs.hold_until_s = fs.delayed, None, math.inf
            fs.action = mode
            self._status("Failsafe activated", severity=mavlink.MAV_SEVERITY_CRITICAL)
            self._set_mode(mode, f"battery failsafe, Hold of COM_FAIL_ACT_T over: {mode.name}")
        level = max(self._battery_level(), fs.warned)
        act = int(p["COM_LOW_BAT_ACT"].value)
        wanted = px4.battery_failsafe_mode(act, level)
        acts = wanted is not None and level > fs.handled and not self.landed
        if level > fs.warned:  # PX4 sends these as events; STATUSTEXT here, as there is no events protocol
            fs.warned = level
            severity, advice = _BATTERY_WARNING_TEXT[level]
            if acts and wanted is not None:
                self._status(f"{level.text}: switching to {px4.FAILSAFE_ACTION_NAME[wanted]}", severity)
            else:
                self._status(f"{level.text}, {advice}", severity)
        if not acts or wanted is None:
            return
        fs.handled = level
        reason = f"battery {level.name.lower()}, COM_LOW_BAT_ACT={act}"
        if fs.delayed is not None:  # a worse level during the Hold: its action follows when the Hold ends
            fs.delayed = wanted
            return
        if wanted is Mode.RTL and self.mode in (Mode.RTL, Mode.LAND):
            fs.action = self.mode  # PX4 restarts no Return and turns no landing into one
            return
        delay = float(p["COM_FAIL_ACT_T"].value)
        in_failsafe = fs.action is not None or (self._offboard.lost and self.mode in (Mode.RTL, Mode.LAND))
        if delay > 0.1 and not in_failsafe:
            fs.delayed, fs.hold_until_s = wanted, self.sim_s + delay
            self._status(f"Failsafe activated: entering Hold for {round(delay)} seconds", mavlink.MAV_SEVERITY_CRITICAL)
            self._set_mode(Mode.HOLD, f"{reason}: Hold {delay:g} s, then {wanted.name}")
            return
        fs.action = wanted
        self._status("Failsafe activated", severity=mavlink.MAV_SEVERITY_CRITICAL)
        self._set_mode(wanted, reason)

    def _no_offboard_signal(self) -> bool:
        loss_t = float(self.params["COM_OF_LOSS_T"].value)
        return self.mode is Mode.OFFBOARD and self.sim_s - self._offboard.last_setpoint_sim > loss_t

    def _disarm(self, reason: str) -> None:
        if self.armed:
            self.armed = False
            self._battery_fs.stand_down()
            self._status(f"Disarmed: {reason}")
            if self.mode is not Mode.TERMINATION:
                self._set_mode(self.mode_after_disarm, f"disarmed ({reason})")

    # ------------------------------------------------------------------ incoming

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        handler: Callable[[Any, float], None] | None = {
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_SET": self._on_param_set,
        }.get(kind)
        if handler is not None:
            handler(msg, now)

    def _on_setpoint(self, msg: Any, now: float) -> None:
        if self.faults.ignore_setpoints or msg.target_system not in (0, self.system_id):
            return
        if msg.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            return
        sp = ReceivedSetpoint(now, self.sim_s, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), msg.yaw)
        self.setpoints.append(sp)
        off = self._offboard
        off.last_setpoint_sim = self.sim_s
        off.setpoint = sp
        # Only the offboard-loss fallback ends when set-points resume; a battery failsafe stays.
        if off.lost and self.armed and self.mode is not Mode.OFFBOARD and not self._battery_fs.in_charge:
            self._set_mode(Mode.OFFBOARD, "offboard setpoints resumed")
            off.lost = False

    def _ack(self, msg: Any, command: int, result: int, progress: int = 0) -> None:
        mav = self.link.mav
        ack = mav.command_ack_encode(command, result, progress, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self._reply.link.send(ack)

    def _on_command(self, msg: Any, now: float) -> None:
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (0, 1):
            return
        cmd = msg.command
        handler = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m: self._mode_request(Mode.RTL),
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda m: self._request(
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            mavlink.MAV_CMD_DO_GRIPPER: lambda m: self._cmd_gripper(m, now),
            mavlink.MAV_CMD_DO_CHANGE_SPEED: lambda m: px4.ACCEPTED,
        }.get(cmd)
        result = px4.UNSUPPORTED if handler is None else handler(msg)
        if result is not None:
            self._ack(msg, cmd, result)

    def _cmd_arm(self, msg: Any) -> int | None:
        want, force = msg.param1, msg.param2 == 21196
        if want not in (0.0, 1.0):
            return None  # PX4 does not answer
        if want == 0.0:
            if self.armed and not self.landed and not force:
                return px4.TEMPORARILY_REJECTED
            self._disarm("commanded")
            return px4.ACCEPTED
        if self.armed:
            return px4.ACCEPTED
        if not force:
            if self.faults.deny_arming or not self.healthy:
                self._status("Arming denied: Resolve system health failures first", severity=3)
                return px4.TEMPORARILY_REJECTED
            if self._no_offboard_signal():
                self._status("Arming denied: No offboard signal", severity=3)
                return px4.TEMPORARILY_REJECTED
        self.armed = True
        level = self._battery_level()  # PX4 acts only on a battery level worse than the one at arming
        self._battery_fs = _BatteryFailsafe(handled=level)
        self._target_ned = self.estimator.reported(self._hex.ned_position())
        self._status("Armed by external command")
        return px4.ACCEPTED

    def _cmd_takeoff(self, msg: Any) -> int:
        if not self.armed:
            return px4.TEMPORARILY_REJECTED
        alt = float(self.params["MIS_TAKEOFF_ALT"].value)
        _, _, d = self._hex.ned_position()
        if math.isfinite(msg.param7):
            self._takeoff_alt_down = -(msg.param7 - self.home_ref.alt_m)
        else:
            self._takeoff_alt_down = d - alt
        self._target_ned = self.estimator.reported(self._hex.ned_position())
        self._set_mode(Mode.TAKEOFF, "takeoff command", user=True)
        return px4.ACCEPTED

    def _cmd_land(self, msg: Any) -> int:
        self._set_mode(Mode.LAND, "land command", user=True)
        return px4.ACCEPTED

    def _cmd_set_mode(self, msg: Any) -> int:
        if not int(msg.param1) & px4.MODE_FLAG_CUSTOM:
            return px4.UNSUPPORTED
        mode = Mode.from_command(int(msg.param2), int(msg.param3))
        if mode is None:
            self._status("Unsupported mode", severity=4)
            return px4.TEMPORARILY_REJECTED
        return self._mode_request(mode)

    def _mode_request(self, mode: Mode) -> int:
        if mode is Mode.OFFBOARD and self.armed:
            fresh = self.sim_s - self._offboard.last_setpoint_sim <= float(self.params["COM_OF_LOSS_T"].value)
            if self.faults.refuse_offboard or not fresh or not self.healthy:
                self._status("Switching to Offboard is currently not available", severity=4)
                return px4.TEMPORARILY_REJECTED
        if mode is Mode.OFFBOARD and self.faults.refuse_offboard:
            return px4.TEMPORARILY_REJECTED
        self._set_mode(mode, "commanded", user=True)
        return px4.ACCEPTED

    def _cmd_interval(self, msg: Any) -> int:
        msg_id, interval_us = int(msg.param1), msg.param2
        port = self._reply  # PX4 sets the rate of the link the command came on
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

    def _cmd_request_message(self, msg: Any) -> int:
        return self._request(int(msg.param1))

    def _request(self, msg_id: int) -> int:
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and not self.home_set:
            return px4.DENIED
        if msg_id != mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION and msg_id not in DEFAULT_RATES_HZ:
            return px4.UNSUPPORTED
        msg = self._message(msg_id)
        if msg is not None:
            self._reply.link.send(msg)
        return px4.ACCEPTED

    def _cmd_gripper(self, msg: Any, now: float) -> int | None:
        if int(self.params["PD_GRIPPER_EN"].value) == 0:
            return None  # PX4 without a gripper configured stays silent
        extra = (msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if (
            int(msg.param1) not in range(0, 7)
            or msg.param2 not in (0.0, 1.0)
            or any(math.isfinite(x) and x != 0.0 for x in extra)
        ):
            return px4.DENIED
        grab = msg.param2 == 1.0
        self.gripper_commands.append(GripperCommand(now, self.sim_s, int(msg.param1), grab))
        self.gripper_grabbed = grab
        if not grab:
            self.drop_payload()  # as the pty EPM's release does: the payload is gone from the dynamics
        else:
            self.attach_payload()  # on the ground: the operator hung it on (in the air: grips nothing)
        self._gripper_done_sim = self.sim_s + float(self.params["PD_GRIPPER_TO"].value)
        return px4.ACCEPTED

    @property
    def gripper_moving(self) -> bool:
        """True while the gripper is still actuating (PD_GRIPPER_TO of sim time after its command)."""
        return self.sim_s < self._gripper_done_sim

    # ------------------------------------------------------------------ parameters

    def _send_param(self, param: px4.Param) -> None:
        names = list(self.params)
        self._reply.link.send(
            self.link.mav.param_value_encode(
                param.name.encode(), param.wire_value(), param.type, len(names), names.index(param.name)
            )
        )

    def _on_param_read(self, msg: Any, now: float) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
        if msg.param_index >= 0:
            names = list(self.params)
            if msg.param_index < len(names):
                self._send_param(self.params[names[msg.param_index]])
            return
        if name in self.params:
            self._send_param(self.params[name])

    def _on_param_list(self, msg: Any, now: float) -> None:
        for param in self.params.values():
            self._send_param(param)

    def _on_param_set(self, msg: Any, now: float) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
        param = self.params.get(name)
        if param is not None and param.set_from_wire(msg.param_value, msg.param_type):
            if name.startswith(("MPC_", "MC_")):
                self._ctrl.set_gains(self._gains())
            self._send_param(param)

    def set_param(self, name: str, value: float | int) -> None:
        """Set a parameter as PX4's ``param set`` does: in its own type (INT32 or FLOAT), the
        MPC_* / MC_* gains taken at once; an unknown name is an error naming it."""
        param = self.params.get(name)
        if param is None:
            raise InvalidArgument(f"the test vehicle has no parameter {name!r}")
        with self._lock:
            param.value = int(value) if param.type == px4.PARAM_INT32 else float(value)
            if name.startswith(("MPC_", "MC_")):
                self._ctrl.set_gains(self._gains())

    # ------------------------------------------------------------------ telemetry

    def _send_due(self, now: float) -> None:
        for port in self._ports:
            if now >= port.next_heartbeat:
                port.next_heartbeat = now + 1.0 / HEARTBEAT_HZ
                port.link.send(self._heartbeat())
                port.scale_rates()
            for msg_id, interval in port.intervals.items():
                if math.isinf(interval) or now < port.next_send.get(msg_id, 0.0):
                    continue
                port.next_send[msg_id] = now + interval / port.rate_mult
                msg = self._message(msg_id)
                if msg is not None:
                    if isinstance(port.link, SerialLink) and msg_id not in port.sizes:
                        port.sizes[msg_id] = len(msg.pack(port.link.mav))
                        port.scale_rates()
                    port.link.send(msg, stream=True)

    def _send_heartbeat(self) -> None:
        self._broadcast(self._heartbeat())

    def _heartbeat(self) -> Any:
        base = self.mode.base_flags | (px4.MODE_FLAG_ARMED if self.armed else 0)
        if self.armed:
            failsafe = self._offboard.lost or self._battery_fs.in_charge
            status = px4.STATE_CRITICAL if failsafe else px4.STATE_ACTIVE
        else:
            status = px4.STATE_STANDBY if self.healthy else px4.STATE_UNINIT
        return self.link.mav.heartbeat_encode(
            int(self.params["MAV_TYPE"].value), px4.MAV_AUTOPILOT_PX4, base, self.mode.custom_mode, status
        )

    def _telemetry_position(self) -> tuple[float, float, float] | None:
        """NED position as the estimator reports it (faults applied), or None before warm-up."""
        if not self.healthy:
            return None
        pos = self.estimator.reported(self._hex.ned_position())
        if self.faults.freeze_position:
            return self._last_position
        if self.faults.corrupt_position == "nan":
            return (math.nan, pos[1], pos[2])
        if self.faults.corrupt_position == "jump":
            pos = (pos[0] + self.faults.jump_m, pos[1], pos[2])
        self._last_position = pos
        return pos

    def _message(self, msg_id: int) -> Any:
        """Message ``msg_id`` as of now (None when there is nothing to report yet)."""
        if not self.home_set and self.healthy:
            self.home_set = True
            self._status("home set")
        mav = self.link.mav
        t_ms = int(self.sim_s * 1000) & 0xFFFFFFFF
        h = self._hex
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            mav_msg = mav.autopilot_version_encode(
                px4.CAPABILITIES, px4.FLIGHT_SW_VERSION, px4.FLIGHT_SW_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                0x26AC, 0x0011, 0x5254_4450_0000_0001,
            )  # fmt: skip
        elif msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            health = px4.SENSORS_HEALTHY if self.healthy else px4.SENSORS_HEALTHY & ~(px4.SENSOR_GPS | px4.SENSOR_AHRS)
            if self.healthy and not self.faults.deny_arming and not self._no_offboard_signal():
                health |= px4.PREARM_CHECK  # PX4: not armable in OFFBOARD without a set-point stream
            enabled = px4.SENSORS_PRESENT | px4.SENSOR_RC
            current = int(self._battery.current_a * 100) if self.report_current else -1
            mav_msg = mav.sys_status_encode(
                px4.SENSORS_PRESENT, enabled, health, 200, int(self._battery.voltage() * 1000), current,
                math.ceil(self._battery.soc * 100), 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
        elif msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            v = self._battery.voltage()
            cells = [int(v / self._battery.cells * 1000)] * self._battery.cells + [65535] * (10 - self._battery.cells)
            current = int(self._battery.current_a * 100) if self.report_current else -1
            consumed = int(self._battery.used_mah) if self.report_current else 0
            charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_OK + int(self._battery_level())  # OK .. EMERGENCY
            mav_msg = mav.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, current,
                consumed, -1, round(self._battery.soc * 100), 0, charge_state,
            )  # fmt: skip
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            s = h.s
            # The simulator's frame is x north / y west / z up: its roll is NED roll, its
            # pitch (positive accelerates north) is nose-down, its yaw is anticlockwise.
            mav_msg = mav.attitude_encode(t_ms, s[6], -s[7], -s[8], s[9], -s[10], -s[11])
        elif msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if self.landed:
                landed = px4.LANDED_ON_GROUND
            elif self.mode is Mode.TAKEOFF:
                landed = px4.LANDED_TAKEOFF
            elif self.mode is Mode.LAND:
                landed = px4.LANDED_LANDING
            else:
                landed = px4.LANDED_IN_AIR
            mav_msg = mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        elif msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            if not self.home_set:
                return None
            r = self.home_ref
            mav_msg = mav.home_position_encode(
                int(r.lat_deg * 1e7), int(r.lon_deg * 1e7), int(r.alt_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0,
            )  # fmt: skip
        elif msg_id == mavlink.MAVLINK_MSG_ID_WIND_COV:
            if self.landed or not self.healthy:
                return None  # PX4's wind estimate exists in flight only
            _, wx, wy = h.env.at(h.s[2])  # x north, y west
            alt = self.cfg.environment.altitude_m + h.s[2]
            bn, be = self.faults.wind_bias_ne_mps
            mav_msg = mav.wind_cov_encode(int(self.sim_s * 1e6), wx + bn, -wy + be, 0.0, 0.0, 0.0, alt, 0.0, 0.0)
        elif msg_id == mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS:
            if not self.healthy:
                return None
            flags = self.estimator.flags(self.faults)
            mav_msg = mav.estimator_status_encode(int(self.sim_s * 1e6), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.5, 0.8)
        elif msg_id in _POSITION_MESSAGES:
            pos = self._telemetry_position()
            if pos is None:
                return None
            mav_msg = self._position_message(msg_id, pos, t_ms)
        else:
            return None
        return mav_msg

    def _position_message(self, msg_id: int, pos: tuple[float, float, float], t_ms: int) -> Any:
        mav = self.link.mav
        vn, ve, vd = self._hex.ned_velocity()
        lat, lon, alt = self.home_ref.to_global(*pos) if math.isfinite(pos[0]) else (math.nan, math.nan, math.nan)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(t_ms, pos[0], pos[1], pos[2], vn, ve, vd)
        if msg_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:  # PX4's: local NED, its velocity NED here, EKF2's reset counter
            nan21 = [math.nan] + [0.0] * 20
            return mav.odometry_encode(
                int(self.sim_s * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, pos[0], pos[1], pos[2],
                [1.0, 0.0, 0.0, 0.0], vn, ve, vd, 0.0, 0.0, 0.0, nan21, nan21, self.estimator.reset_counter,
                mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            )  # fmt: skip
        lat_e7 = int(lat * 1e7) if math.isfinite(lat) else 0x7FFFFFFF
        lon_e7 = int(lon * 1e7) if math.isfinite(lon) else 0x7FFFFFFF
        alt_mm = int(alt * 1000) if math.isfinite(alt) else 0
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            hdg = int((math.degrees(-self._hex.s[8]) % 360.0) * 100)
            return mav.global_position_int_encode(
                t_ms, lat_e7, lon_e7, alt_mm, int(-pos[2] * 1000), int(vn * 100), int(ve * 100), int(vd * 100), hdg
            )
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            speed = int(math.hypot(vn, ve) * 100)
            return mav.gps_raw_int_encode(int(self.sim_s * 1e6), 3, lat_e7, lon_e7, alt_mm, 80, 110, speed, 65535, 12)
        return mav.altitude_encode(
            int(self.sim_s * 1e6), alt, alt, -pos[2], -pos[2], -pos[2], math.nan
        )  # ALTITUDE: monotonic, amsl, local, relative, terrain, bottom clearance


class _ParamView:
    """PX4 parameters by attribute name, for :meth:`Px4Gains.from_params`."""

    def __init__(self, params: dict[str, px4.Param]) -> None:
        self._params = params

    def __getattr__(self, name: str) -> float | int:
        return self._params[name].value
