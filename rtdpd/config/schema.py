"""The configuration's schema: frozen dataclasses, one per YAML section, with each field's rules.

The dataclass defaults *are* the embedded default (the DJI F550 of the paper's Table 1);
``config/rtdpd.yaml`` spells the same values out with comments, and a test keeps the two
equal. A field's range, unit and choices are in its metadata (:mod:`rtdpd.config.validation`),
and the comment written with it is its meaning in docs/configuration.md (tools/gen_docs.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rtdpd.config.validation import FieldRules, rules_field
from rtdpd.config.validation import choice_field as _choice
from rtdpd.config.validation import num_field as _num
from rtdpd.config.validation import vec_field as _vec
from rtdpd.hellman import HELLMAN_EXPONENTS

#: PX4 COM_OBL_RC_ACT values that end the flight when the companion computer goes silent:
#: the only ones ``link.safe_offboard_loss_actions`` may list.
OFFBOARD_LOSS_ENDS_FLIGHT: dict[int, str] = {3: "Return", 4: "Land", 6: "Terminate", 7: "Disarm"}
#: COM_OBL_RC_ACT values that leave an unattended vehicle in the air (0 is PX4's default).
OFFBOARD_LOSS_KEEPS_FLYING: dict[int, str] = {0: "Position", 1: "Altitude", 2: "Manual", 5: "Hold"}
#: The rotor counts the simulator has layouts for (``airframe.rotor_count``).
ROTOR_COUNTS: dict[int, str] = {4: "quadrotor", 6: "hexarotor", 8: "octorotor"}


@dataclass(frozen=True)
class FrameDragConfig:
    """Bluff-body drag of the bare airframe; the area seen by the air changes with pitch."""

    coefficient: float = _num(1.1, 0.0, 3.0)
    frontal_area_m2: float = _num(0.075, 0.0, 2.0, unit="m^2")
    top_area_m2: float = _num(0.15, 0.0, 2.0, unit="m^2")
    #: F = −k·V on the air-relative velocity, on top of the quadratic term: how PX4's SIH
    #: simulator models the whole airframe (SIH_KDV). 0 for the F550.
    linear_n_per_mps: float = _num(0.0, 0.0, 100.0, unit="N/(m/s)")


@dataclass(frozen=True)
class AirframeConfig:
    """The multi-rotor itself (Table 1, Section 2.2.2) and the limits it flies within."""

    name: str = "DJI F550"
    mass_kg: float = _num(3.4, 0.0, 100.0, lo_open=True, unit="kg")
    arm_length_m: float = _num(0.27, 0.0, 5.0, lo_open=True, unit="m")
    rotor_count: int = rules_field(6, FieldRules(allowed=ROTOR_COUNTS))
    #: Rotor layout (rtdpd.sim.multirotor.LAYOUTS): PX4's generic "x" or "plus" frame for the
    #: rotor count, or "paper_hex", the paper's six rotors (a hexa + in its numbering).
    geometry: str = _choice("paper_hex", ("paper_hex", "x", "plus"))
    thrust_coefficient: float = _num(9.85e-6, 0.0, 1.0, lo_open=True, unit="N s^2/rad^2")
    torque_coefficient: float = _num(1.6e-7, 0.0, 1.0, lo_open=True, unit="N m s^2/rad^2")
    power_coefficient: float = _num(2e-8, 0.0, 1.0, lo_open=True, unit="W/(rad/s)^exponent")
    power_exponent: float = _num(3.3659, 1.0, 5.0)
    propeller_diameter_in: float = _num(9.4, 1.0, 80.0, unit="inch")
    max_velocity_mps: float = _num(12.0, 0.0, 40.0, lo_open=True, unit="m/s")
    max_tilt_deg: float = _num(35.0, 0.0, 60.0, lo_open=True, unit="deg")
    max_accel_mps2: float = _num(3.0, 0.0, 20.0, lo_open=True, unit="m/s^2")
    velocity_rise_time_s: float = _num(0.5, 0.0, 10.0, unit="s")
    max_thrust_ratio: float = _num(2.0, 1.0, 10.0)
    inertia_kgm2: tuple[float, float, float] = _vec((0.037, 0.037, 0.05), 0.0, 100.0)
    #: First-order lag of each rotor's thrust behind its command (PX4 SIH's SIH_T_TAU); 0 is
    #: the paper's model, rotor speeds that follow the mixer at once.
    motor_time_constant_s: float = _num(0.0, 0.0, 1.0, unit="s")
    frame_drag: FrameDragConfig = field(default_factory=FrameDragConfig)

    @property
    def disc_area_m2(self) -> float:
        """Swept area of one propeller (Eq. 28's A)."""
        radius = 0.5 * self.propeller_diameter_in * 0.0254
        return math.pi * radius * radius


@dataclass(frozen=True)
class ControllerConfig:
    """Cascaded controllers of Section 3.1 with Table 1's gains (simulator and mission hold).

    Velocity gains map m/s of error to radians of tilt; attitude gains map radians to
    newtons of differential thrust (the u₁, u₂ of Eqs. 11-12). Keys marked "not in
    Table 1" close loops the paper does not list.
    """

    position_kp: float = _num(0.4, 0.0, 100.0, unit="1/s")
    altitude_kp: float = _num(1.0, 0.0, 100.0, unit="1/s")
    vertical_velocity_kp: float = _num(3.0, 0.0, 100.0, unit="1/s")
    velocity_kp: float = _num(0.15, 0.0, 100.0, unit="rad/(m/s)")
    velocity_ki: float = _num(0.001, 0.0, 100.0, unit="rad/m")
    velocity_kd: float = _num(0.04, 0.0, 100.0, unit="rad/(m/s^2)")
    attitude_kp: float = _num(20.0, 0.0, 1000.0, unit="N/rad")
    attitude_ki: float = _num(0.0, 0.0, 1000.0, unit="N/(rad s)")
    attitude_kd: float = _num(8.0, 0.0, 1000.0, unit="N s/rad")
    yaw_kp: float = _num(2.0, 0.0, 1000.0, unit="N m/rad")
    yaw_kd: float = _num(0.8, 0.0, 1000.0, unit="N m s/rad")
    max_tilt_deg: float = _num(45.0, 1.0, 80.0, unit="deg")
    max_speed_mps: float = _num(12.0, 0.1, 40.0, unit="m/s")
    max_climb_mps: float = _num(3.0, 0.1, 20.0, unit="m/s")
    drag_feedforward: bool = True


@dataclass(frozen=True)
class SimConfig:
    """The 6-DOF simulator's integration and loop rates."""

    dt_s: float = _num(0.002, 1e-4, 0.002, unit="s")
    attitude_rate_hz: float = _num(250.0, 50.0, 5000.0, unit="Hz")
    control_rate_hz: float = _num(100.0, 10.0, 1000.0, unit="Hz")
    mission_rate_hz: float = _num(50.0, 1.0, 500.0, unit="Hz")
    log_rate_hz: float = _num(20.0, 1.0, 500.0, unit="Hz")
    max_rotor_speed_rad_s: float = _num(1200.0, 100.0, 10000.0, unit="rad/s")
    rotor_inertia_kgm2: float = _num(3e-5, 0.0, 1.0, unit="kg m^2")
    timeout_s: float = _num(900.0, 1.0, 86400.0, unit="s")
    controller: str = _choice("px4", ("px4", "paper"))


@dataclass(frozen=True)
class Px4Config:
    """PX4 v1.15 multicopter control parameters, by PX4's names, with PX4's defaults and ranges.

    The test vehicle serves them over the parameter protocol and flies with them; ``rtdpd
    simulate`` with ``sim.controller: px4`` uses the same values; the mission reads the
    velocity-loop gains to lead PX4's response (the daemon takes them from the autopilot).
    """

    MPC_XY_P: float = _num(0.95, 0.0, 2.0, unit="1/s")
    MPC_XY_VEL_P_ACC: float = _num(1.8, 1.2, 5.0, unit="1/s")
    MPC_XY_VEL_I_ACC: float = _num(0.4, 0.0, 60.0, unit="1/s^2")
    MPC_XY_VEL_D_ACC: float = _num(0.2, 0.1, 2.0)
    MPC_Z_P: float = _num(1.0, 0.1, 1.5, unit="1/s")
    MPC_Z_VEL_P_ACC: float = _num(4.0, 2.0, 15.0, unit="1/s")
    MPC_Z_VEL_I_ACC: float = _num(2.0, 0.2, 3.0, unit="1/s^2")
    MPC_Z_VEL_D_ACC: float = _num(0.0, 0.0, 2.0)
    MPC_XY_VEL_MAX: float = _num(12.0, 0.0, 20.0, unit="m/s")
    MPC_Z_VEL_MAX_UP: float = _num(3.0, 0.5, 8.0, unit="m/s")
    MPC_Z_VEL_MAX_DN: float = _num(1.5, 0.5, 4.0, unit="m/s")
    MPC_TILTMAX_AIR: float = _num(45.0, 20.0, 89.0, unit="deg")
    MPC_THR_HOVER: float = _num(0.5, 0.1, 0.8)
    MPC_USE_HTE: int = _num(1, 0, 1)
    MPC_THR_MIN: float = _num(0.12, 0.05, 1.0)
    MPC_THR_MAX: float = _num(1.0, 0.0, 1.0)
    MPC_THR_XY_MARG: float = _num(0.3, 0.0, 0.5)
    MPC_VEL_LP: float = _num(0.0, 0.0, 50.0, unit="Hz")
    MPC_VELD_LP: float = _num(5.0, 0.0, 50.0, unit="Hz")
    MPC_ACC_HOR: float = _num(3.0, 2.0, 15.0, unit="m/s^2")
    MPC_XY_CRUISE: float = _num(5.0, 3.0, 20.0, unit="m/s")
    MPC_TKO_SPEED: float = _num(1.5, 1.0, 5.0, unit="m/s")
    MPC_LAND_SPEED: float = _num(0.7, 0.6, 5.0, unit="m/s")
    MC_ROLL_P: float = _num(6.5, 0.0, 12.0, unit="1/s")
    MC_PITCH_P: float = _num(6.5, 0.0, 12.0, unit="1/s")
    MC_YAW_P: float = _num(2.8, 0.0, 5.0, unit="1/s")
    MC_ROLLRATE_MAX: float = _num(220.0, 0.0, 1800.0, unit="deg/s")
    MC_PITCHRATE_MAX: float = _num(220.0, 0.0, 1800.0, unit="deg/s")
    MC_YAWRATE_MAX: float = _num(200.0, 0.0, 1800.0, unit="deg/s")


@dataclass(frozen=True)
class MissionConfig:
    """The mission logic shared by the simulator and the daemon."""

    setpoint_lead_s: float = _num(1.0, 0.0, 5.0, unit="s")
    px4_lag_s: float = _num(0.2, 0.0, 2.0, unit="s")
    approach_kp: float = _num(1.0, 0.05, 5.0, unit="1/s")
    handback_drift_m: float = _num(0.1, 0.01, 10.0, unit="m")
    handback_settle_max_s: float = _num(15.0, 0.0, 120.0, unit="s")
    learn_wind: bool = False
    wind_tau_s: float = _num(3.0, 0.1, 60.0, unit="s")
    wind_step_mps: float = _num(0.5, 0.05, 5.0, unit="m/s")
    wind_max_mps: float = _num(15.0, 0.5, 40.0, unit="m/s")
    arrival_tolerance_m: float = _num(0.3, 0.01, 10.0, unit="m")
    arrival_speed_mps: float = _num(0.2, 0.01, 5.0, unit="m/s")
    stale_after_s: float = _num(1.0, 0.05, 10.0, unit="s")
    position_tolerance_m: float = _num(2.0, 0.1, 100.0, unit="m")
    position_tolerance_growth_mps: float = _num(0.5, 0.0, 10.0, unit="m/s")
    frozen_after_m: float = _num(0.5, 0.05, 50.0, unit="m")
    max_goal_distance_m: float = _num(5000.0, 1.0, 100_000.0, unit="m")
    min_battery_percent: float = _num(20.0, 0.0, 100.0, unit="%")
    #: Hand PX4 the vehicle at B once it has stayed within arrival_tolerance_m and below
    #: arrival_speed_mps this long, even while the integrator copy still predicts some drift.
    handback_dwell_s: float = _num(2.0, 0.1, 60.0, unit="s")


@dataclass(frozen=True)
class PayloadConfig:
    """The carried cube (Section 3.4). Table 1 says 0.586 kg; Section 3.7 flies it as weightless.

    ``attached`` None ("auto") follows the mass: a payload of 0 kg is not carried, so a vehicle
    flown without one is not modelled with the cube's drag; the paper's weightless cube of
    Section 3.7 says ``attached: true``.
    """

    attached: bool | None = None
    mass_kg: float = _num(0.0, 0.0, 50.0, unit="kg")
    frontal_area_m2: float = _num(0.12, 0.0, 5.0, unit="m^2")
    drag_coefficient: float = _num(1.05, 0.0, 3.0)

    @property
    def carried(self) -> bool:
        """Whether the model carries the payload: ``attached``, or with "auto" a mass above 0."""
        return self.mass_kg > 0.0 if self.attached is None else self.attached

    @property
    def carried_mass_kg(self) -> float:
        return self.mass_kg if self.carried else 0.0

    @property
    def cd_area_m2(self) -> float:
        return self.drag_coefficient * self.frontal_area_m2 if self.carried else 0.0


@dataclass(frozen=True)
class PlannerConfig:
    """RTDP settings (Section 2). ``None`` normalisers mean: from the transition table."""

    interval_m: float = _num(1.0, 0.01, 100.0, unit="m")
    horizon_stages: int = _num(10, 1, 200)
    dv_mps: float = _num(0.1, 0.01, 5.0, unit="m/s")
    v_max_mps: float = _num(12.0, 0.0, 40.0, lo_open=True, unit="m/s")
    default_lambda: float = _num(0.5, 0.0, 1.0)
    terminal_cost: str = _choice("transition", ("transition", "hold"))
    terminal_cost_factor: float = _num(10.0, 0.0, 1000.0)
    energy_norm_j: float | None = _num(None, 0.0, 1e9, lo_open=True, unit="J")
    time_norm_s: float | None = _num(None, 0.0, 1e6, lo_open=True, unit="s")


@dataclass(frozen=True)
class EnvironmentConfig:
    """Where the transport happens: ISA air at this altitude (AMSL), wind by the power law
    (Eq. 26) at the height above the ground below."""

    altitude_m: float = _num(10.0, -500.0, 20000.0, unit="m")
    ground_elevation_m: float = _num(0.0, -500.0, 9000.0, unit="m")
    wind_speed_mps: float = _num(0.0, 0.0, 40.0, unit="m/s")
    wind_height_m: float = _num(10.0, 0.0, 1000.0, lo_open=True, unit="m")
    wind_from_deg: float = _num(0.0, -360.0, 360.0, unit="deg")
    hellman: float | str = rules_field("neutral-coast", FieldRules(choices=tuple(HELLMAN_EXPONENTS), lo=0.0, hi=1.0))

    @property
    def hellman_exponent(self) -> float:
        if isinstance(self.hellman, str):
            return HELLMAN_EXPONENTS[self.hellman]
        return float(self.hellman)


@dataclass(frozen=True)
class GripperConfig:
    """The payload gripper (Section 5's EPM on an Arduino), see rtdpd.io.gripper."""

    backend: str = _choice("none", ("serial", "mavlink", "virtual", "none"))
    port: str = ""
    baudrate: int = _num(115200, 300, 4_000_000, unit="baud")
    grab_command: str = "GRAB\n"
    release_command: str = "RELEASE\n"
    status_command: str = "STATUS\n"
    ok_prefix: str = "OK"
    error_prefix: str = "ERR"
    reply_timeout_s: float = _num(1.0, 0.05, 30.0, unit="s")
    reopen_interval_s: float = _num(1.0, 0.0, 60.0, unit="s")
    magnetise_s: float = _num(0.75, 0.0, 30.0, unit="s")
    release_s: float = _num(1.2, 0.0, 30.0, unit="s")
    mavlink_instance: int = _num(1, 0, 6)


@dataclass(frozen=True)
class LinkConfig:
    """The daemon's MAVLink connection to the autopilot (MAVSDK)."""

    url: str = "udpin://0.0.0.0:14540"
    connect_timeout_s: float = _num(30.0, 1.0, 3600.0, unit="s")
    health_timeout_s: float = _num(90.0, 1.0, 3600.0, unit="s")
    max_offboard_loss_s: float = _num(2.0, 0.1, 10.0, unit="s")
    safe_offboard_loss_actions: tuple[int, ...] = rules_field(
        (3, 4),
        FieldRules(
            allowed=OFFBOARD_LOSS_ENDS_FLIGHT,
            refused=OFFBOARD_LOSS_KEEPS_FLYING,
            refused_why="keeps the vehicle flying after the companion computer is lost, "
            "which defeats the daemon's interlock",
            min_items=1,
        ),
    )
    telemetry_rate_hz: float = _num(30.0, 1.0, 100.0, unit="Hz")
    lost_after_s: float = _num(1.5, 0.2, 30.0, unit="s")
    call_timeout_s: float = _num(3.0, 0.5, 60.0, unit="s")
    command_retry_s: float = _num(6.0, 0.5, 60.0, unit="s")
    mavsdk_log_level: str = _choice("warning", ("debug", "info", "warning", "error"))
    forward_url: str = ""
    system_id: int | None = _num(None, 1, 255)


@dataclass(frozen=True)
class ServiceConfig:
    """The daemon: set-point loop, watchdog, control socket, flight logs."""

    setpoint_rate_hz: float = _num(20.0, 10.0, 50.0, unit="Hz")
    watchdog_s: float = _num(0.5, 0.1, 5.0, unit="s")
    socket_path: str = "/run/rtdpd/rtdpd.sock"
    log_dir: str = "/var/lib/rtdpd/flights"
    takeoff_altitude_m: float = _num(10.0, 1.0, 500.0, unit="m")
    log_rate_hz: float = _num(10.0, 1.0, 100.0, unit="Hz")
    max_connections: int = _num(64, 1, 900)  # pyserial uses select(), which fails on fds >= 1024
    idle_timeout_s: float = _num(5.0, 0.1, 3600.0, unit="s")
    # The set-point sender thread (rtdpd.io.realtime): a real-time policy for it alone, else a nice value.
    setpoint_sched_policy: str = _choice("rr", ("rr", "fifo", "none"))
    setpoint_sched_priority: int = _num(20, 1, 99)
    setpoint_nice: int = _num(-10, -20, 19)


@dataclass(frozen=True)
class PowerConfig:
    """The battery / power sensor logged beside every flight (rtdpd.io.power)."""

    backend: str = _choice("mavlink", ("mavlink", "serial", "virtual", "none"))
    port: str = ""
    baudrate: int = _num(115200, 300, 4_000_000, unit="baud")
    line_format: str = "{voltage},{current}"
    battery_rate_hz: float = _num(10.0, 0.1, 100.0, unit="Hz")
    # Plausibility (rtdpd.mission.power_check): a reading outside these is rejected, named, marked.
    stale_after_s: float = _num(5.0, 0.5, 600.0, unit="s")  # silent this long: the sensor is lost
    max_power_factor: float = _num(1.5, 1.0, 10.0)  # x the airframe's full-thrust power
    min_power_factor: float = _num(0.3, 0.0, 1.0)  # x its hover power, in the air
    px4_current_tolerance_a: float = _num(5.0, 0.0, 10_000.0, unit="A")  # against PX4's own current
    px4_current_tolerance_pct: float = _num(30.0, 0.0, 1000.0, unit="%")  # ... or this share of it
    disagree_after_s: float = _num(2.0, 0.0, 60.0, unit="s")  # a disagreement with PX4 must last this long
    # A leg's measured energy this far off the predicted (% of it) is a warning (rtdpd.mission.energy_mismatch).
    energy_mismatch_pct: float = _num(25.0, 1.0, 1000.0, unit="%")


@dataclass(frozen=True)
class BatteryConfig:
    """Will the battery suffice (rtdpd.mission.energy_budget): checked at mission start and in flight.

    ``reserve_pct`` of ``capacity_wh`` is never planned into: 20 % is the common field rule,
    because a lithium pack's voltage collapses below it, the remaining % is least accurate
    there, and the pilot needs that energy for the unplanned (wind, a go-around, a landing spot).
    """

    enabled: bool = True
    capacity_wh: float = _num(74.0, 1.0, 100_000.0, unit="Wh")
    reserve_pct: float = _num(20.0, 0.0, 90.0, unit="%")
    check_margin: float = _num(1.1, 1.0, 3.0)
    action: str = _choice("land", ("hold", "land", "return"))
    #: Cells in series (an airframe file's pack; the test vehicle's follows it, rtdpd.airframe_battery).
    cells: int = _num(4, 1, 14)


@dataclass(frozen=True)
class EnvelopeConfig:
    """The flight envelope of a leg (rtdpd.mission.envelope): bounds beyond which the vehicle is
    not flying what the plan commands, each with the time it must persist. Units as PX4's
    (m, m/s, s); the tilt limit and braking are PX4's own (MPC_TILTMAX_AIR, MPC_ACC_HOR)."""

    enabled: bool = True
    alt_err_max_m: float = _num(3.0, 0.5, 100.0, unit="m")
    alt_err_time_s: float = _num(0.5, 0.0, 30.0, unit="s")
    vz_err_max_mps: float = _num(1.5, 0.3, 20.0, unit="m/s")
    vz_err_time_s: float = _num(1.0, 0.1, 30.0, unit="s")
    ground_time_s: float = _num(0.3, 0.0, 10.0, unit="s")
    overspeed_mps: float = _num(3.0, 0.5, 40.0, unit="m/s")
    overspeed_time_s: float = _num(1.0, 0.1, 30.0, unit="s")
    speed_window_s: float = _num(5.0, 0.5, 30.0, unit="s")
    recede_m: float = _num(5.0, 0.5, 1000.0, unit="m")
    recede_time_s: float = _num(3.0, 0.5, 60.0, unit="s")
    progress_m: float = _num(1.0, 0.1, 100.0, unit="m")
    progress_timeout_s: float = _num(15.0, 2.0, 600.0, unit="s")
    wind_tilt_fraction: float = _num(0.9, 0.5, 1.0)
    wind_min_speed_mps: float = _num(0.5, 0.0, 10.0, unit="m/s")
    wind_time_s: float = _num(2.0, 0.5, 60.0, unit="s")


@dataclass(frozen=True)
class VehicleConfig:
    """The PX4-like test vehicle (``rtdpd sim-vehicle``, the tests, ``rtdpd demo``)."""

    warmup_s: float = _num(5.0, 0.0, 120.0, unit="s")
    report_current: bool = False
    home_lat_deg: float = _num(47.397742, -90.0, 90.0, unit="deg")
    home_lon_deg: float = _num(8.545594, -180.0, 180.0, unit="deg")
    battery_cells: int = _num(4, 1, 14)
    battery_capacity_mah: float = _num(5000.0, 100.0, 100000.0, unit="mAh")


@dataclass(frozen=True)
class TelemetryConfig:
    """Window checks of the telemetry (rtdpd.mission.consistency): position against integrated velocity."""

    window_s: float = _num(30.0, 1.0, 300.0, unit="s")
    tolerance_m: float = _num(2.0, 0.1, 100.0, unit="m")
    growth_mps: float = _num(0.4, 0.0, 10.0, unit="m/s")
    knee_s: float = _num(12.0, 0.0, 300.0, unit="s")
    drift_mps: float = _num(0.1, 0.0, 10.0, unit="m/s")
    height_tolerance_m: float = _num(1.0, 0.1, 100.0, unit="m")
    height_growth_mps: float = _num(0.15, 0.0, 10.0, unit="m/s")
    confirm_s: float = _num(0.3, 0.0, 5.0, unit="s")


@dataclass(frozen=True)
class GcsConfig:
    """Mission commands from a ground station (MAV_CMD_USER_1..4 through PX4's forwarding; rtdpd.service.gcs)."""

    enabled: bool = True
    component_id: int = _num(191, 2, 255)  # MAV_COMP_ID_ONBOARD_COMPUTER; 0 is broadcast, 1 PX4's own
    ground_stations: tuple[int, ...] = rules_field((255,), FieldRules(lo=1, hi=255))  # MAVLink system ids


@dataclass(frozen=True)
class Config:
    """The whole rtdpd configuration."""

    airframe: AirframeConfig = field(default_factory=AirframeConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    payload: PayloadConfig = field(default_factory=PayloadConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    px4: Px4Config = field(default_factory=Px4Config)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    power: PowerConfig = field(default_factory=PowerConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    gcs: GcsConfig = field(default_factory=GcsConfig)

    @property
    def total_mass_kg(self) -> float:
        return self.airframe.mass_kg + self.payload.carried_mass_kg
