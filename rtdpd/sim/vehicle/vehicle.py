"""A PX4-like MAVLink vehicle flying the 6-DOF simulator, for MAVSDK (or a virtual link) to fly.

:class:`TestVehicle` wires the rooms that each hold one of PX4's (v1.15) jobs: :mod:`.commander`
(modes, arming, failsafes), :mod:`.navigator` (what each mode flies), :mod:`.commands` (COMMAND_LONG
and the gripper), :mod:`.parameters`, :mod:`.streams` (what goes out when; HEARTBEAT as PX4 with
MAV_TYPE by rotor count), :mod:`.battery`, :mod:`.body` (physics, payload), :mod:`.estimator` (the
position estimate's faults: no position, home or arming before the warm-up), over :mod:`.link`.

Clocks: PX4's timers run on the simulated clock ``sim_s``, as SITL in lockstep (COM_OF_LOSS_T,
COM_FAIL_ACT_T, COM_DISARM_LAND, PD_GRIPPER_TO, the warm-up). The links (faults, stream rates) run on
:func:`rtdpd.clock.now`: wall time when the vehicle runs its thread (:meth:`TestVehicle.start`, at
``speed_factor`` x wall time; a starved loop slows the simulation down rather than jump ahead, so load
cannot fake a set-point gap), or the caller's clock when it steps a virtual vehicle itself
(:meth:`TestVehicle.step_to`). Not modelled: RC and manual modes (they only hold position), missions,
geofence, the ground tilt limit and spool-up, sensors and EKF innovations, MAVLink FTP, events,
signing, RADIO_STATUS flow control.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections.abc import Callable
from typing import Any

from rtdpd import clock
from rtdpd.config import Config
from rtdpd.errors import InvalidArgument, VehicleLinkError
from rtdpd.physics.geo import GeoReference
from rtdpd.sim.multirotor import Environment6Dof, Multirotor, MultirotorParams
from rtdpd.sim.px4_control import Px4Control
from rtdpd.sim.vehicle import px4
from rtdpd.sim.vehicle.battery import Battery, warning_level
from rtdpd.sim.vehicle.body import Body
from rtdpd.sim.vehicle.commander import Commander
from rtdpd.sim.vehicle.commands import Commands
from rtdpd.sim.vehicle.estimator import EstimatorModel
from rtdpd.sim.vehicle.link import (
    MessageSink,
    SerialEndpoint,
    SerialLink,
    UdpLink,
    VirtualPort,
    mavlink,
    open_gcs_link,
    open_link,
)
from rtdpd.sim.vehicle.navigator import TYPE_MASK_POSITION_VELOCITY, TYPE_MASK_VELOCITY, Navigator
from rtdpd.sim.vehicle.parameters import Parameters, gains
from rtdpd.sim.vehicle.px4 import BatteryWarning, Mode
from rtdpd.sim.vehicle.records import GripperCommand, ModeChange, OffboardState, ReceivedSetpoint, VehicleFaults
from rtdpd.sim.vehicle.streams import (
    DEFAULT_RATES_HZ,
    GCS_RATES_HZ,
    HEARTBEAT_HZ,
    WIND_COV_HZ,
    Link,
    Port,
    Streams,
)

__all__ = [
    "DEFAULT_RATES_HZ",
    "GCS_RATES_HZ",
    "HEARTBEAT_HZ",
    "WIND_COV_HZ",
    "GripperCommand",
    "Link",
    "ModeChange",
    "ReceivedSetpoint",
    "TestVehicle",
    "VehicleFaults",
]

#: Most simulated time one loop iteration may advance: a thread starved on a loaded machine slows the
#: simulation down (as lockstep SITL does) instead of jumping, which would fake a gap in the set-points.
_MAX_CATCH_UP_S = 0.1

Vec3 = tuple[float, float, float]


class TestVehicle:
    """A simulated PX4 on its links; :meth:`start` runs it in a background thread, or a caller steps
    a virtual one (:meth:`virtual`, :meth:`step_to`) in simulated time.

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
        gcs_virtual: bool = False,
    ) -> None:
        """``headwind_mps`` replaces ``environment.wind_speed_mps`` for this vehicle alone (the
        wind near the ground, from ``wind_from_deg``; negative: from the opposite side), so
        the daemon's config can know a different wind than the one flown in. With
        ``wind_estimate`` it sends WIND_COV in flight, as a PX4 whose EKF2 estimates the wind
        (drag or airspeed fusion) does: here the true air velocity at its height.

        ``virtual``: the offboard link is a :class:`VirtualPort` (no wire; ``address`` and ``serial``
        are ignored) whose messages go to ``on_message`` or its queue; step it with :meth:`step_to`.
        ``gcs_virtual``: the GCS link is a virtual port too (:attr:`gcs_port`), instead of UDP."""
        if not (math.isfinite(speed_factor) and 0.1 <= speed_factor <= 50.0):
            raise InvalidArgument(f"speed factor must be within [0.1, 50], got {speed_factor!r}")
        vc = cfg.vehicle
        self.cfg = cfg
        self.system_id = system_id  # MAV_SYS_ID: a second vehicle on the same link has another
        self.speed_factor = speed_factor
        self.warmup_s = vc.warmup_s if warmup_s is None else warmup_s
        self.report_current = vc.report_current if report_current is None else report_current
        self.link: Link = open_link(address, serial, system_id, seed, virtual=virtual, on_message=on_message)
        self.gcs_link: UdpLink | VirtualPort | None = None
        rates = DEFAULT_RATES_HZ | ({mavlink.MAVLINK_MSG_ID_WIND_COV: WIND_COV_HZ} if wind_estimate else {})
        ports = [Port("offboard", self.link, rates)]
        if gcs_address is not None or gcs_virtual:
            try:
                self.gcs_link = open_gcs_link(gcs_address, seed + 1, virtual=gcs_virtual)
            except VehicleLinkError:
                self.link.close()
                raise
            ports.append(Port("gcs", self.gcs_link, GCS_RATES_HZ))
        self._build(cfg, headwind_mps, seed, record_track, ports)

    def _build(self, cfg: Config, headwind_mps: float | None, seed: int, record_track: bool, ports: list[Port]) -> None:
        """The airframe, PX4's control and the rooms, and the flight state at power-on."""
        vc = cfg.vehicle
        self.faults = VehicleFaults()
        self.estimator = EstimatorModel()  # the position estimate PX4 reports and flies
        self.params = px4.default_params(cfg.px4)
        self.params["MAV_TYPE"].value = px4.MAV_TYPE_BY_ROTORS[cfg.airframe.rotor_count]
        self.home_ref = GeoReference(vc.home_lat_deg, vc.home_lon_deg, cfg.environment.altitude_m)
        air = Environment6Dof(cfg, headwind_mps)
        self._hex = Multirotor(MultirotorParams.from_config(cfg), air, cfg.sim.dt_s, 2 * cfg.sim.dt_s)
        self._hex.omega2 = [0.0] * self._hex.rotor_count
        hp = self._hex.p
        self._ctrl = Px4Control(gains(self.params), hp.mass_kg, hp.max_total_thrust_n, (hp.ix, hp.iy, hp.iz))
        self._battery = Battery(vc.battery_cells, vc.battery_capacity_mah)
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.streams = Streams(self, ports)
        self.commander = Commander(self)
        self.navigator = Navigator(self)
        self.commands = Commands(self)
        self.parameters = Parameters(self)
        self.body = Body(self)
        self._handlers: dict[str, Callable[[Any, float], None]] = {
            "COMMAND_LONG": self.commands.on_command,
            "COMMAND_INT": self.commands.on_command,
            "SET_POSITION_TARGET_LOCAL_NED": self.commander.on_setpoint,
            "PARAM_REQUEST_READ": self.parameters.on_read,
            "PARAM_REQUEST_LIST": self.parameters.on_list,
            "PARAM_SET": self.parameters.on_set,
        }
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
        self._target_ned: Vec3 = (0.0, 0.0, 0.0)
        self._takeoff_alt_down = 0.0
        self._landed_since: float | None = None
        self._offboard = OffboardState()
        self._energy_j = 0.0
        self._boot_wall = clock.now()
        self._steps = 0
        #: (sim s, north, east, down, v north, v east, v down, mode) every control period, when recording.
        self.track: list[tuple[float, float, float, float, float, float, float, str]] | None = (
            [] if record_track else None
        )

    # ------------------------------------------------------------------ stepped by a caller (virtual)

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

    @property
    def gcs_port(self) -> VirtualPort:
        """The virtual GCS port (``gcs_virtual=True``): a ground station's side of PX4's second link."""
        if not isinstance(self.gcs_link, VirtualPort):
            raise VehicleLinkError("this test vehicle has no virtual GCS link (construct it with gcs_virtual=True)")
        return self.gcs_link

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
                self.streams.send_due(clock.now())
            if self._steps >= last_step:
                return

    # ------------------------------------------------------------------ on its own thread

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
        for port in self.streams.ports:
            port.link.close()

    def __enter__(self) -> TestVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _receive_all(self, now: float) -> None:
        """Handle what every port received, answering on the port each message came from."""
        streams = self.streams
        for port in streams.ports:
            for msg in port.link.receive():
                with self._lock:
                    streams.forward(port, msg)
                    streams.reply = port
                    self._handle(msg, now)
                    streams.reply = streams.ports[0]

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
                self.streams.send_due(now)
            time.sleep(0.002)

    def _handle(self, msg: Any, now: float) -> None:
        handler = self._handlers.get(msg.get_type())
        if handler is not None:
            handler(msg, now)

    # ------------------------------------------------------------------ what tests read

    @property
    def position_ned(self) -> Vec3:
        with self._lock:
            return self._hex.ned_position()

    @property
    def velocity_ned(self) -> Vec3:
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
            return warning_level(self._battery, self.params)

    @property
    def battery_failsafe_active(self) -> bool:
        """True while PX4's battery failsafe flies the vehicle (its Hold delay, Return or Land)."""
        return self.commander.battery_fs.in_charge

    @property
    def gripper_moving(self) -> bool:
        """True while the gripper is still actuating (PD_GRIPPER_TO of sim time after its command)."""
        return self.sim_s < self.commands.gripper_done_sim

    def setpoints_since(self, wall_s: float) -> list[ReceivedSetpoint]:
        with self._lock:
            return [s for s in self.setpoints if s.wall_s >= wall_s]

    def _telemetry_position(self) -> Vec3 | None:
        """NED position as the estimator reports it (faults applied), or None before warm-up."""
        return self.estimator.telemetry(self._hex.ned_position(), self.faults) if self.healthy else None

    # ------------------------------------------------------------------ what tests do to it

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
            self.streams.ports[0].link = self.link

    @property
    def payload_attached(self) -> bool:
        """Whether the 6-DOF vehicle still carries the payload's mass and drag."""
        with self._lock:
            return self.body.payload_attached()

    def drop_payload(self) -> None:
        """The payload falls away (the EPM let go): its mass and drag leave the dynamics at once;
        PX4's hover-thrust estimator (MPC_USE_HTE) is taken as converged on the new mass."""
        with self._lock:
            self.body.drop_payload()

    def attach_payload(self) -> bool:
        """A grab on the ground: the configuration's payload (its mass and drag) is back in the
        dynamics, as when the operator hangs it on and the EPM grips. In the air a grab grips
        nothing. Returns whether the vehicle now carries it (False too without a payload configured)."""
        with self._lock:
            self.body.attach_payload()
            return self.payload_attached

    def mode_change_from_gcs(self, mode: Mode) -> int:
        """A ground station's (or pilot's) MAV_CMD_DO_SET_MODE to ``mode``, taken through the same handler as
        one on the wire: a user's mode change, so set-points that keep arriving do not bring OFFBOARD back.

        Returns PX4's MAV_RESULT; the COMMAND_ACK would go to the ground station, so none is sent here.
        """
        if not isinstance(mode, Mode):
            raise InvalidArgument(f"mode must be a Mode, got {mode!r}")
        with self._lock:
            return self.commands.set_mode(self.commands.set_mode_message(mode))

    def set_param(self, name: str, value: float | int) -> None:
        """Set a parameter as PX4's ``param set`` does: in its own type (INT32 or FLOAT), the
        MPC_* / MC_* gains taken at once; an unknown name is an error naming it."""
        if name not in self.params:
            raise InvalidArgument(f"the test vehicle has no parameter {name!r}")
        with self._lock:
            self.parameters.set(name, value)

    # ------------------------------------------------------------------ offline (replays)

    def hover(self, position_ned_m: Vec3, mode: Mode = Mode.OFFBOARD) -> None:
        """Put an offline vehicle armed and hovering at a point, in ``mode`` (PX4 after take-off)."""
        self.body.hover(position_ned_m, mode)

    def offboard(self, velocity_ned_mps: Vec3, position_ned_m: Vec3 | None = None, yaw_rad: float = 0.0) -> None:
        """A set-point as MAVSDK's set_velocity_ned (or set_position_velocity_ned with a position) sends it."""
        mask = TYPE_MASK_VELOCITY if position_ned_m is None else TYPE_MASK_POSITION_VELOCITY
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

    # ------------------------------------------------------------------ control and physics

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
        self.body.physics_step(dt, self._steps)
        self._steps += 1
        self.sim_s = self._steps * dt

    def _control(self, dt: float) -> None:
        """One control period; PX4's timers (offboard loss, Hold delay, auto-disarm) all run on ``sim_s``."""
        power = self._hex.electrical_power_w() if self.armed else 0.0
        self._energy_j += power * dt
        self._battery.draw(power, dt, self.faults.battery_drain_per_s)
        self.estimator.update(self.sim_s, dt, self.faults)
        if not self.armed:
            return
        self.commander.check_failsafes()
        self.navigator.fly_mode(dt)

    # ------------------------------------------------------------------ kept for tests that poke inside

    def _on_setpoint(self, msg: Any, now: float) -> None:
        self.commander.on_setpoint(msg, now)

    def _on_param_set(self, msg: Any, now: float) -> None:
        self.parameters.on_set(msg, now)

    def _cmd_gripper(self, msg: Any, now: float) -> int | None:
        return self.commands.gripper(msg, now)

    def _send_heartbeat(self) -> None:
        self.streams.broadcast(self.streams.heartbeat())

    def _message(self, msg_id: int) -> Any:
        return self.streams.message(msg_id)
