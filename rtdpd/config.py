"""Configuration: YAML mapped onto frozen dataclasses, validated key by key.

The dataclass defaults *are* the embedded default (the DJI F550 of the paper's Table 1);
``config/rtdpd.yaml`` spells the same values out with comments, and a test keeps the two
equal. Every error names the dotted key path and what is allowed, because the person
reading it is standing next to a drone with a laptop.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import os
import reprlib
import types
import typing
from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent, Event, NodeEvent, ScalarEvent
from yaml.nodes import MappingNode, Node, ScalarNode
from yaml.resolver import BaseResolver, Resolver

from rtdpd import airframe_battery, airframes, files
from rtdpd.errors import ConfigError, FileRefused
from rtdpd.hellman import HELLMAN_EXPONENTS

# --------------------------------------------------------------------------- helpers


def _num(
    default: float | None,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> Any:
    """A numeric field with an allowed range carried in its metadata."""
    return field(
        default=default,
        metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "unit": unit},
    )


def _choice(default: str, choices: tuple[str, ...]) -> Any:
    return field(default=default, metadata={"choices": choices})


def _vec(default: tuple[float, ...], lo: float | None = None, hi: float | None = None) -> Any:
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": False, "hi_open": False})


#: PX4 COM_OBL_RC_ACT values that end the flight when the companion computer goes silent:
#: the only ones ``link.safe_offboard_loss_actions`` may list.
OFFBOARD_LOSS_ENDS_FLIGHT: dict[int, str] = {3: "Return", 4: "Land", 6: "Terminate", 7: "Disarm"}
#: COM_OBL_RC_ACT values that leave an unattended vehicle in the air (0 is PX4's default).
OFFBOARD_LOSS_KEEPS_FLYING: dict[int, str] = {0: "Position", 1: "Altitude", 2: "Manual", 5: "Hold"}
#: The rotor counts the simulator has layouts for (``airframe.rotor_count``).
ROTOR_COUNTS: dict[int, str] = {4: "quadrotor", 6: "hexarotor", 8: "octorotor"}

#: MAVSDK 4's connection schemes (its cli_arg.cpp; udp:// and tcp:// are deprecated there).
LINK_SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial", "serial_flowcontrol")
#: The baud rates MAVSDK 4's serial connection accepts (others fail with BAUDRATE_UNKNOWN).
SERIAL_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000,
                1500000, 2000000, 2500000, 3000000, 3500000, 4000000)  # fmt: skip


@dataclass(frozen=True)
class LinkUrl:
    """A MAVSDK connection URL taken apart: ``host``/``port`` for UDP and TCP, ``path``/``baud`` for serial."""

    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 0

    @property
    def serial(self) -> bool:
        return self.scheme in ("serial", "serial_flowcontrol")

    @property
    def loopback(self) -> bool:
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False


def parse_link_url(key: str, url: str) -> LinkUrl:
    """Check ``url`` as MAVSDK 4 would parse it (``udpin://HOST:PORT``, ``serial:///dev/ttyACM0:921600``)
    and say what is wrong naming ``key``: MAVSDK itself only answers CONNECTION_URL_INVALID."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in LINK_SCHEMES:
        hint = (
            " (deprecated in MAVSDK: use udpin:// to listen or udpout:// to send)" if scheme in ("udp", "tcp") else ""
        )
        raise ConfigError(
            key, f"must start with one of {', '.join(s + '://' for s in LINK_SCHEMES)}; got {_show(url)}{hint}"
        )
    where, colon, number = rest.rpartition(":")
    if scheme in ("serial", "serial_flowcontrol"):
        if not colon or not where.startswith("/"):
            raise ConfigError(
                key, f"must be {scheme}:///path/to/device:BAUD (e.g. serial:///dev/ttyACM0:921600); got {_show(url)}"
            )
        if not number.isdigit() or int(number) not in SERIAL_BAUDS:
            raise ConfigError(key, f"baud rate must be one of {', '.join(map(str, SERIAL_BAUDS))}; got {_show(number)}")
        return LinkUrl(scheme, path=where, baud=int(number))
    if not colon or not where:
        raise ConfigError(key, f"must be {scheme}://HOST:PORT; got {_show(url)}")
    if not number.isdigit() or not 1 <= int(number) <= 65535:
        raise ConfigError(key, f"port must be a number within 1..65535; got {_show(number)}")
    if scheme.endswith("out") and where == "0.0.0.0":
        raise ConfigError(key, f"{scheme}:// needs the address to send to; 0.0.0.0 only works with {scheme[:-3]}in://")
    return LinkUrl(scheme, host=where, port=int(number))


# --------------------------------------------------------------------------- schema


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
    rotor_count: int = field(default=6, metadata={"allowed": ROTOR_COUNTS})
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
    hellman: float | str = field(
        default="neutral-coast", metadata={"choices": tuple(HELLMAN_EXPONENTS), "lo": 0.0, "hi": 1.0}
    )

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
    safe_offboard_loss_actions: tuple[int, ...] = field(
        default=(3, 4),
        metadata={
            "allowed": OFFBOARD_LOSS_ENDS_FLIGHT,
            "refused": OFFBOARD_LOSS_KEEPS_FLYING,
            "refused_why": "keeps the vehicle flying after the companion computer is lost, "
            "which defeats the daemon's interlock",
            "min_items": 1,
        },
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
    ground_stations: tuple[int, ...] = field(default=(255,), metadata={"lo": 1, "hi": 255})  # MAVLink system ids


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


# --------------------------------------------------------------------------- limits

#: A config file larger than this is refused before it is parsed (the shipped one is 9 KiB).
MAX_FILE_BYTES = 256 * 1024
#: Deepest nesting of mappings and lists (the schema needs 4).
MAX_DEPTH = 32
#: Most YAML values (scalars, lists, mappings) in one file (the shipped one has 254).
MAX_NODES = 10_000
#: Longest scalar in a file and longest string value (a path, a URL, a serial command).
MAX_STRING_CHARS = 4096
#: Most digits a number may be written with; checked before int() or float() sees it.
MAX_NUMBER_DIGITS = 30
#: Values quoted in error messages are cut to this many characters.
SHOW_CHARS = 60

_SHOW = reprlib.Repr()
_SHOW.maxstring = SHOW_CHARS
_SHOW.maxother = SHOW_CHARS
_SHOW.maxlong = SHOW_CHARS
_SHOW.maxlevel = 2
for _attr in ("maxlist", "maxtuple", "maxdict", "maxset", "maxfrozenset", "maxdeque", "maxarray"):
    setattr(_SHOW, _attr, 4)


def _show(value: object) -> str:
    """A short, one-line rendering of any value for an error message.

    A pilot's terminal should not fill with a 4000-digit number (whose repr Python may even
    refuse) or a megabyte string, so everything is cut to about :data:`SHOW_CHARS`.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        digits = int(value.bit_length() * math.log10(2)) + 1
        return f"{'a negative' if value < 0 else 'an'} integer of about {digits} digits"
    text = " ".join(_SHOW.repr(value).split())
    return text if len(text) <= SHOW_CHARS else text[: SHOW_CHARS - 3] + "..."


def _show_key(key: object) -> str:
    """A mapping key as it appears in a dotted path (strings unquoted, everything short)."""
    if isinstance(key, str):
        text = " ".join(key.split()) or repr(key)
        return text if len(text) <= SHOW_CHARS else text[: SHOW_CHARS - 3] + "..."
    return _show(key)


# --------------------------------------------------------------------------- validation


def _type_name(tp: Any) -> str:
    names = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
    if tp in names:
        return names[tp]
    return getattr(tp, "__name__", str(tp))


def _check_range(path: str, value: int | float, meta: typing.Mapping[str, Any]) -> None:
    """Range check that never converts: an int of any size compares exactly with the bounds
    (``math.isfinite`` or ``float()`` would raise OverflowError on a 4000-digit one)."""
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(path, f"must be a finite number, got {_show(value)}")
    lo_ok = lo is None or (value > lo if meta.get("lo_open") else value >= lo)
    hi_ok = hi is None or (value < hi if meta.get("hi_open") else value <= hi)
    if not (lo_ok and hi_ok):
        left = "(" if meta.get("lo_open") else "["
        right = ")" if meta.get("hi_open") else "]"
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        raise ConfigError(path, f"must be within {left}{lo}, {hi}{right}{unit}, got {_show(value)}")


def _check_allowed(path: str, value: int, meta: typing.Mapping[str, Any]) -> None:
    """An integer restricted to a set of named values (``link.safe_offboard_loss_actions``)."""
    allowed: dict[int, str] = meta["allowed"]
    if value in allowed:
        return
    listing = ", ".join(f"{k} ({v})" for k, v in allowed.items())
    refused: dict[int, str] = meta.get("refused", {})
    if value in refused:
        raise ConfigError(path, f"{value} ({refused[value]}) {meta['refused_why']}; allowed: {listing}")
    raise ConfigError(path, f"must be one of {listing}; got {_show(value)}")


def _coerce_scalar(path: str, tp: Any, value: Any, meta: typing.Mapping[str, Any]) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"must be true or false, got {_show(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"must be an integer, got {_show(value)}")
        if "allowed" in meta:
            _check_allowed(path, value, meta)
        _check_range(path, value, meta)
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"must be a number, got {_show(value)}")
        _check_range(path, value, meta)
        try:
            number = float(value)
        except OverflowError as exc:  # an int beyond 1.8e308 in a field without bounds
            raise ConfigError(path, f"must be a finite number, got {_show(value)}") from exc
        if not math.isfinite(number):
            raise ConfigError(path, f"must be a finite number, got {_show(value)}")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"must be a string, got {_show(value)}")
        if len(value) > MAX_STRING_CHARS:
            raise ConfigError(path, f"is {len(value)} characters long; at most {MAX_STRING_CHARS} are allowed")
        if "\x00" in value:  # a path or device name with NUL fails deep inside os calls
            raise ConfigError(path, "must not contain a NUL character")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(path, f"must be one of {', '.join(choices)}; got {_show(value)}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # pragma: no cover


def _coerce(path: str, tp: Any, value: Any, meta: typing.Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        options = typing.get_args(tp)
        if type(None) in options and (value is None or (isinstance(value, str) and value == "auto")):
            return None
        if str in options and isinstance(value, str):
            return _coerce_scalar(path, str, value, meta)
        if bool in options and isinstance(value, bool):
            return value
        number = next((o for o in options if o in (float, int)), None)
        if number is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            return _coerce_scalar(path, number, value, meta)
        allowed = ["true or false"] if bool in options else []
        if number is not None:
            allowed.append(_type_name(number))
        if meta.get("choices"):
            allowed.append("one of " + ", ".join(meta["choices"]))
        if type(None) in options:
            allowed.append("auto")
        raise ConfigError(path, f"must be {' or '.join(allowed)}; got {_show(value)}")
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[int, ...]: any length
            if not isinstance(value, (list, tuple)):
                raise ConfigError(path, f"must be a list, got {_show(value)}")
            if len(value) < meta.get("min_items", 0):
                of = ", ".join(f"{k} ({v})" for k, v in meta.get("allowed", {}).items()) or "the allowed values"
                raise ConfigError(path, f"must list at least {meta['min_items']} of {of}; got {_show(value)}")
            return tuple(_coerce_scalar(f"{path}[{i}]", args[0], v, meta) for i, v in enumerate(value))
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(path, f"must be a list of {len(args)} numbers, got {_show(value)}")
        return tuple(
            _coerce_scalar(f"{path}[{i}]", a, v, meta) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path)
    return _coerce_scalar(path, tp, value, meta)


def _build(cls: Any, data: Any, path: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path or "(top level)", f"must be a mapping of keys, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if not isinstance(key, str) or key not in fields:
            where = f"{path}.{_show_key(key)}" if path else _show_key(key)
            raise ConfigError(where, f"unknown key; allowed here: {', '.join(fields)}")
    values = {}
    for name, f in fields.items():
        if name in data:
            where = f"{path}.{name}" if path else name
            values[name] = _coerce(where, hints[name], data[name], f.metadata)
    return cls(**values)


def _check_link(link: LinkConfig) -> None:
    """The autopilot link and the forwarded one: MAVSDK URLs; a forward only to this machine or a cable."""
    main = parse_link_url("link.url", link.url)
    if not link.forward_url:
        return
    fwd = parse_link_url("link.forward_url", link.forward_url)
    if not fwd.serial and not fwd.loopback:
        raise ConfigError(
            "link.forward_url",
            f"{fwd.host} is not loopback: the autopilot link is shared only with programs on this computer "
            "(127.0.0.1, e.g. mavlink-router or QGroundControl over SSH) or over a serial port",
        )
    if fwd == main or (fwd.serial and main.serial and fwd.path == main.path):
        raise ConfigError("link.forward_url", "must differ from link.url")


def _cross_checks(cfg: Config) -> None:
    _check_link(cfg.link)
    a = cfg.airframe
    if a.geometry == "paper_hex" and a.rotor_count != 6:
        raise ConfigError(
            "airframe.geometry",
            f"paper_hex is the paper's six-rotor frame; for {a.rotor_count} rotors use x or plus",
        )
    if cfg.planner.v_max_mps > cfg.airframe.max_velocity_mps:
        raise ConfigError(
            "planner.v_max_mps",
            f"{cfg.planner.v_max_mps} m/s exceeds airframe.max_velocity_mps {cfg.airframe.max_velocity_mps} m/s",
        )
    env = cfg.environment
    if env.altitude_m <= env.ground_elevation_m:
        raise ConfigError(
            "environment.altitude_m",
            f"{env.altitude_m} m is not above environment.ground_elevation_m ({env.ground_elevation_m} m)",
        )
    if cfg.planner.dv_mps > cfg.planner.v_max_mps:
        raise ConfigError("planner.dv_mps", f"must not exceed planner.v_max_mps ({cfg.planner.v_max_mps})")
    states = cfg.planner.v_max_mps / cfg.planner.dv_mps
    if states > 2000:
        raise ConfigError("planner.dv_mps", f"gives {states:.0f} velocity states; at most 2000 are allowed")
    pl = cfg.planner
    if (pl.energy_norm_j is None) != (pl.time_norm_s is None):
        # Eq. 7 needs the pair: their ratio is λ's exchange rate, one alone means nothing.
        given, missing = ("energy_norm_j", "time_norm_s")
        if pl.energy_norm_j is None:
            given, missing = missing, given
        raise ConfigError(
            f"planner.{missing}",
            f"set both energy_norm_j and time_norm_s, or neither (planner.{given} is set, {missing} is auto)",
        )


def config_from_dict(data: Any, source: str | None = None) -> Config:
    """Validate a parsed mapping into a :class:`Config`; errors name the key path."""
    try:
        cfg = _build(Config, data, "")
        _cross_checks(cfg)
    except ConfigError as exc:
        if (named := _with_source(exc, source)) is exc:
            raise
        raise named from exc
    return cfg


def _with_source(exc: ConfigError, source: str | None) -> ConfigError:
    """The same error, naming the file it came from (if it does not already)."""
    if source is not None and exc.source is None:
        return ConfigError(exc.path, exc.problem, source)
    return exc


# --------------------------------------------------------------------------- the file


def _read_bytes(path: Path) -> bytes:
    """At most :data:`MAX_FILE_BYTES` of a regular file, without ever blocking (the shared
    guards of :mod:`rtdpd.files`: a FIFO, a device or a directory is refused by name)."""
    try:
        return files.read_bytes(path, MAX_FILE_BYTES, "a config file")
    except FileRefused as exc:
        raise ConfigError(exc.where, exc.problem) from exc


def _decode(data: bytes) -> str:
    """Strict UTF-8, or an error naming the byte (a UTF-16 file says so)."""
    try:
        return files.decode(data, "")
    except FileRefused as exc:
        raise ConfigError(exc.where, exc.problem) from exc


# --------------------------------------------------------------------------- the YAML loader

_TAG = "tag:yaml.org,2002:"
#: The only YAML types a config uses. Everything else (!!binary, !!timestamp, !!set, !!omap,
#: !!python/..., local tags) is refused by name rather than turned into an object.
_ALLOWED_TAGS = frozenset(_TAG + t for t in ("null", "bool", "int", "float", "str", "seq", "map"))


def _tag_name(tag: str) -> str:
    return "!!" + tag[len(_TAG) :] if tag.startswith(_TAG) else tag


def _at(mark: Any, problem: str) -> ConfigError:
    """A ConfigError located at a YAML mark (``line N``)."""
    return ConfigError(f"line {mark.line + 1}" if mark is not None else "(file)", problem)


class _BoundedResolver(BaseResolver):
    """YAML 1.1's implicit types without timestamps, ``=`` and ``<<``: a plain ``2024-05-01``
    stays a string (an airframe name may look like a date) and merge keys are just keys."""

    yaml_implicit_resolvers: dict[Any, list[tuple[str, Any]]] = {  # noqa: RUF012 - PyYAML's own class-level table
        first: [(tag, rx) for tag, rx in resolvers if tag in _ALLOWED_TAGS]
        for first, resolvers in Resolver.yaml_implicit_resolvers.items()
    }


class _BoundedComposer(Composer, SafeConstructor, _BoundedResolver):
    """PyYAML's composer and safe constructor with limits on what a file may make us build.

    Anchors and aliases are refused outright (a config has no use for them, and a few
    hundred bytes of nested aliases expand to gigabytes); nesting, the number of values and
    each scalar's length are bounded; numbers are refused before ``int()``/``float()`` when
    written with too many digits; duplicate keys are errors rather than silently last-wins
    (two ``link:`` sections would otherwise drop the first one's settings).
    """

    def __init__(self) -> None:
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        _BoundedResolver.__init__(self)
        self._depth = 0
        self._nodes = 0

    # supplied by the parser the loaders below mix in (PyYAML's or libyaml's)
    peek_event: typing.Callable[[], Event]

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        event = self.peek_event()
        mark = event.start_mark
        if isinstance(event, AliasEvent) or (isinstance(event, NodeEvent) and event.anchor is not None):
            raise _at(mark, "YAML anchors and aliases (&name, *name) are not allowed in an rtdpd config")
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise _at(mark, f"more than {MAX_NODES} YAML values; a config has a few hundred")
        if self._depth >= MAX_DEPTH:
            raise _at(mark, f"nested deeper than {MAX_DEPTH} levels")
        if isinstance(event, ScalarEvent) and len(event.value) > MAX_STRING_CHARS:
            raise _at(mark, f"a value of {len(event.value)} characters; at most {MAX_STRING_CHARS} are allowed")
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if node is None:  # PyYAML composes a node for every event it peeked; None would be its bug
            raise _at(mark, "the YAML parser returned no value here")
        if node.tag not in _ALLOWED_TAGS:
            raise _at(mark, f"the YAML tag {_show(_tag_name(node.tag))} is not allowed in an rtdpd config")
        return node

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        mapping: dict[Any, Any] = super().construct_mapping(node, deep=deep)
        if len(mapping) != len(node.value):
            first: dict[Any, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if isinstance(key, Hashable) and key in first:
                    raise _at(key_node.start_mark, f"duplicate key {_show_key(key)} (first on line {first[key]})")
                first[key] = key_node.start_mark.line + 1
        return mapping

    def _number_text(self, node: ScalarNode) -> str:
        text = str(self.construct_scalar(node))
        if sum(c.isalnum() for c in text) > MAX_NUMBER_DIGITS:
            raise _at(node.start_mark, f"a number written with more than {MAX_NUMBER_DIGITS} digits: {_show(text)}")
        return text

    def construct_bounded_int(self, node: ScalarNode) -> int:
        text = self._number_text(node)
        try:
            return int(SafeConstructor.construct_yaml_int(self, node))
        except ValueError as exc:  # "0x_" matches YAML 1.1's int pattern; an explicit !!int may hold anything
            raise _at(node.start_mark, f"{_show(text)} is not an integer") from exc

    def construct_bounded_float(self, node: ScalarNode) -> float:
        text = self._number_text(node)
        try:
            return float(SafeConstructor.construct_yaml_float(self, node))
        except ValueError as exc:
            raise _at(node.start_mark, f"{_show(text)} is not a number") from exc

    def construct_bounded_bool(self, node: ScalarNode) -> bool:
        try:
            return bool(SafeConstructor.construct_yaml_bool(self, node))
        except KeyError as exc:  # an explicit !!bool on something that is not yes/no/true/false/on/off
            raise _at(node.start_mark, f"{_show(node.value)} is not true or false") from exc


# typed loosely: types-PyYAML binds a constructor's first argument to PyYAML's own loader classes
_BOUNDED_CONSTRUCTORS: dict[str, typing.Callable[[Any, Any], Any]] = {
    "int": _BoundedComposer.construct_bounded_int,
    "float": _BoundedComposer.construct_bounded_float,
    "bool": _BoundedComposer.construct_bounded_bool,
}
for _kind, _construct in _BOUNDED_CONSTRUCTORS.items():
    _BoundedComposer.add_constructor(_TAG + _kind, _construct)


class _PythonLoader(_BoundedComposer, yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser):
    """The bounded loader on PyYAML's pure-Python scanner and parser."""

    def __init__(self, text: str) -> None:
        yaml.reader.Reader.__init__(self, text)
        yaml.scanner.Scanner.__init__(self)
        yaml.parser.Parser.__init__(self)
        _BoundedComposer.__init__(self)


try:
    from yaml._yaml import CParser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    _Loader: type[Any] = _PythonLoader
else:

    class _CLoader(_BoundedComposer, CParser):
        """The bounded loader on libyaml's scanner and parser (events from C, nodes in Python)."""

        def __init__(self, text: str) -> None:
            CParser.__init__(self, text)
            _BoundedComposer.__init__(self)

    _Loader = _CLoader


def parse_yaml(text: str, *, loader: type[Any] | None = None) -> Any:
    """Parse config text with the bounded loader; any problem is a :class:`ConfigError` at a line.

    Control characters are looked for first, so their error has a line like every other one.
    """
    bad = yaml.reader.Reader.NON_PRINTABLE.search(text)
    if bad is not None:
        line = text.count("\n", 0, bad.start()) + 1
        raise ConfigError(f"line {line}", f"control character U+{ord(bad.group()):04X} is not allowed in YAML")
    parser = (loader or _Loader)(text)
    try:
        return parser.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        parts = [str(part) for part in (exc.context, exc.problem) if part]
        problem = " ".join(", ".join(parts or ["syntax error"]).split())
        if len(problem) > 2 * SHOW_CHARS:
            problem = problem[: 2 * SHOW_CHARS - 3] + "..."
        raise _at(mark, f"not valid YAML: {problem}") from exc
    except yaml.YAMLError as exc:  # ReaderError and friends: no mark, and a multi-line str()
        raise ConfigError("(file)", f"not valid YAML: {_show(' '.join(str(exc).split()))}") from exc
    finally:
        parser.dispose()


def _read_config_file(path: str | Path) -> Any:
    """Parsed YAML of a file, through the bounded reader; errors name the file."""
    try:
        return parse_yaml(_decode(_read_bytes(Path(path))))
    except ConfigError as exc:
        if (named := _with_source(exc, str(path))) is exc:
            raise
        raise named from exc


def load_config(path: str | Path | None = None, airframe: str | Path | None = None) -> Config:
    """Read a YAML file (or return the embedded default when ``path`` is None), with an
    airframe file laid over it.

    ``airframe`` is a bundled airframe's name (:func:`bundled_airframes`: ``f550``,
    ``sih_quadx``) or the path of an airframe file (see :func:`airframe_overlay`); its keys
    win over the main file's, which keeps everything it does not set.

    Whatever the files hold, the outcome is a :class:`Config` or a :class:`ConfigError`
    naming the file, in bounded time and memory (see the limits above).
    """
    source = None if path is None else str(path)
    main = None if path is None else _read_config_file(path)
    cfg = Config() if path is None else config_from_dict(main, source=source)
    if airframe is None:
        return cfg
    base = dataclasses.asdict(cfg)
    overlay = airframe_battery.with_battery(airframe_overlay(airframe), main, base["battery"])
    return config_from_dict(_merged(base, overlay), source=config_source(path, airframe))


def config_source(path: str | Path | None, airframe: str | Path | None) -> str | None:
    """How an error names a configuration: the file, and the airframe laid over it."""
    if airframe is None:
        return None if path is None else str(path)
    return f"{'the embedded default' if path is None else path} with airframe {airframe}"


# --------------------------------------------------------------------------- airframe files

#: Sections an airframe file may hold; of ``sim`` only the keys that describe the motors.
AIRFRAME_SECTIONS = ("airframe", "controller", "payload", "battery", "sim")
AIRFRAME_SIM_KEYS = ("max_rotor_speed_rad_s", "rotor_inertia_kgm2")


def _plain(value: Any) -> Any:
    """Dataclass-dict values as YAML would give them (tuples as lists)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def bundled_airframes() -> dict[str, dict[str, Any]]:
    """The airframes rtdpd ships, name → airframe-file data (fresh copies).

    ``f550`` is the embedded default's airframe and motors, so ``--airframe f550`` puts a
    main file's airframe back to the paper's; the others are in :mod:`rtdpd.airframes`.
    """
    sim = SimConfig()
    f550 = {
        "airframe": _plain(dataclasses.asdict(AirframeConfig())),
        "battery": {key: getattr(BatteryConfig(), key) for key in airframe_battery.AIRFRAME_BATTERY_KEYS},
        "sim": {key: getattr(sim, key) for key in AIRFRAME_SIM_KEYS},
    }
    return {"f550": f550, **{name: _plain(data) for name, data in airframes.BUNDLED.items()}}


def airframe_overlay(airframe: str | Path) -> dict[str, Any]:
    """The data of an airframe file, by bundled name or path, checked key by key.

    A name that is not bundled is read as a file (through the same bounded reader as a
    config) when it looks like one: it has a directory part or a ``.yaml``/``.yml`` suffix,
    or exists. The file must hold an ``airframe:`` section and nothing but
    :data:`AIRFRAME_SECTIONS`; errors name the file.
    """
    bundled = bundled_airframes()
    text = str(airframe)
    if text in bundled:
        return bundled[text]
    names = ", ".join(bundled)
    if not text or "\x00" in text:
        raise ConfigError("(airframe)", f"{_show(text)} is not an airframe name or file; bundled: {names}")
    path = Path(text)
    if path.parent == Path(".") and path.suffix not in (".yaml", ".yml") and not os.path.lexists(path):
        raise ConfigError("(airframe)", f"unknown airframe {_show(text)}; bundled: {names}, or give an airframe file")
    data = _read_config_file(path)
    try:
        _check_airframe_file(data)
    except ConfigError as exc:
        if (named := _with_source(exc, text)) is exc:
            raise
        raise named from exc
    return data


def _check_airframe_file(data: Any) -> None:
    if not isinstance(data, dict):
        raise ConfigError("(top level)", f"must be a mapping of keys, got {type(data).__name__}")
    allowed = f"an airframe file holds {', '.join(AIRFRAME_SECTIONS[:-1])} and sim ({', '.join(AIRFRAME_SIM_KEYS)})"
    for key in data:
        if key not in AIRFRAME_SECTIONS:
            raise ConfigError(_show_key(key), f"not an airframe setting; {allowed}")
    if "airframe" not in data:
        raise ConfigError("airframe", f"missing: an airframe file needs this section ({allowed})")
    sim = data.get("sim")
    if isinstance(sim, dict):
        for key in sim:
            if key not in AIRFRAME_SIM_KEYS:
                raise ConfigError(f"sim.{_show_key(key)}", f"not an airframe setting; {allowed}")
    battery = data.get("battery")
    if isinstance(battery, dict):
        for key in battery:
            if key not in airframe_battery.AIRFRAME_BATTERY_KEYS:
                keys = ", ".join(airframe_battery.AIRFRAME_BATTERY_KEYS)
                where = f"battery.{_show_key(key)}"
                raise ConfigError(where, f"not an airframe setting; an airframe's battery holds {keys}")
    _build(Config, data, "")  # every key and value as a config file would be checked


def _merged(base: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overlay``'s values; mappings merge key by key, anything else replaces."""
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def replace_in(cfg: Config, section: str, **changes: Any) -> Config:
    """Return ``cfg`` with fields of one section changed, validated like a file would be."""
    current = dataclasses.asdict(cfg)
    current[section].update(changes)
    return config_from_dict(current)
