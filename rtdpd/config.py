"""Configuration: YAML mapped onto frozen dataclasses, validated key by key.

The dataclass defaults *are* the embedded default (the DJI F550 of the paper's Table 1);
``config/rtdpd.yaml`` spells the same values out with comments, and a test keeps the two
equal. Every error names the dotted key path and what is allowed, because the person
reading it is standing next to a drone with a laptop.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import yaml

from rtdpd.errors import ConfigError
from rtdpd.physics.wind import HELLMAN_EXPONENTS

# --------------------------------------------------------------------------- helpers


def _num(
    default: float,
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


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class FrameDragConfig:
    """Bluff-body drag of the bare airframe; the area seen by the air changes with pitch."""

    coefficient: float = _num(1.1, 0.0, 3.0)
    frontal_area_m2: float = _num(0.075, 0.0, 2.0, unit="m^2")
    top_area_m2: float = _num(0.15, 0.0, 2.0, unit="m^2")


@dataclass(frozen=True)
class AirframeConfig:
    """The multi-rotor itself (Table 1, Section 2.2.2) and the limits it flies within."""

    name: str = "DJI F550"
    mass_kg: float = _num(3.4, 0.0, 100.0, lo_open=True, unit="kg")
    arm_length_m: float = _num(0.27, 0.0, 5.0, lo_open=True, unit="m")
    rotor_count: int = _num(6, 3, 16)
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
    px4_setpoint_shaping: bool = False
    px4_jerk_max_mps3: float = _num(8.0, 0.1, 100.0, unit="m/s^3")


@dataclass(frozen=True)
class MissionConfig:
    """The mission logic shared by the simulator and the daemon."""

    setpoint_lead_s: float = _num(1.0, 0.0, 5.0, unit="s")
    arrival_tolerance_m: float = _num(0.3, 0.01, 10.0, unit="m")
    arrival_speed_mps: float = _num(0.2, 0.01, 5.0, unit="m/s")
    stale_after_s: float = _num(0.5, 0.05, 10.0, unit="s")
    position_tolerance_m: float = _num(2.0, 0.1, 100.0, unit="m")
    position_tolerance_growth_mps: float = _num(0.5, 0.0, 10.0, unit="m/s")
    frozen_after_m: float = _num(0.5, 0.05, 50.0, unit="m")
    max_goal_distance_m: float = _num(5000.0, 1.0, 100_000.0, unit="m")
    min_battery_percent: float = _num(20.0, 0.0, 100.0, unit="%")


@dataclass(frozen=True)
class PayloadConfig:
    """The carried cube (Section 3.4). Table 1 says 0.586 kg; Section 3.7 flies it as weightless."""

    attached: bool = True
    mass_kg: float = _num(0.0, 0.0, 50.0, unit="kg")
    frontal_area_m2: float = _num(0.12, 0.0, 5.0, unit="m^2")
    drag_coefficient: float = _num(1.05, 0.0, 3.0)

    @property
    def carried_mass_kg(self) -> float:
        return self.mass_kg if self.attached else 0.0

    @property
    def cd_area_m2(self) -> float:
        return self.drag_coefficient * self.frontal_area_m2 if self.attached else 0.0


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
    energy_norm_j: float | None = _num(None, 0.0, 1e9, lo_open=True, unit="J")  # type: ignore[arg-type]
    time_norm_s: float | None = _num(None, 0.0, 1e6, lo_open=True, unit="s")  # type: ignore[arg-type]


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
    safe_offboard_loss_actions: tuple[int, ...] = field(default=(3, 4), metadata={"lo": 0, "hi": 7})
    telemetry_rate_hz: float = _num(30.0, 1.0, 100.0, unit="Hz")
    lost_after_s: float = _num(1.5, 0.2, 30.0, unit="s")
    call_timeout_s: float = _num(3.0, 0.5, 60.0, unit="s")
    command_retry_s: float = _num(6.0, 0.5, 60.0, unit="s")


@dataclass(frozen=True)
class ServiceConfig:
    """The daemon: set-point loop, watchdog, control socket, flight logs."""

    setpoint_rate_hz: float = _num(20.0, 10.0, 50.0, unit="Hz")
    watchdog_s: float = _num(0.5, 0.1, 5.0, unit="s")
    socket_path: str = "/run/rtdpd/rtdpd.sock"
    log_dir: str = "/var/lib/rtdpd/flights"
    takeoff_altitude_m: float = _num(10.0, 1.0, 500.0, unit="m")
    log_rate_hz: float = _num(10.0, 1.0, 100.0, unit="Hz")
    max_connections: int = _num(64, 1, 4096)
    idle_timeout_s: float = _num(5.0, 0.1, 3600.0, unit="s")


@dataclass(frozen=True)
class PowerConfig:
    """The battery / power sensor logged beside every flight (rtdpd.io.power)."""

    backend: str = _choice("mavlink", ("mavlink", "serial", "virtual", "none"))
    port: str = ""
    baudrate: int = _num(115200, 300, 4_000_000, unit="baud")
    line_format: str = "{voltage},{current}"
    battery_rate_hz: float = _num(10.0, 0.1, 100.0, unit="Hz")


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
class Config:
    """The whole rtdpd configuration."""

    airframe: AirframeConfig = field(default_factory=AirframeConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    payload: PayloadConfig = field(default_factory=PayloadConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    power: PowerConfig = field(default_factory=PowerConfig)

    @property
    def total_mass_kg(self) -> float:
        return self.airframe.mass_kg + self.payload.carried_mass_kg


# --------------------------------------------------------------------------- validation


def _type_name(tp: Any) -> str:
    names = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
    if tp in names:
        return names[tp]
    return getattr(tp, "__name__", str(tp))


def _check_range(path: str, value: float, meta: typing.Mapping[str, Any]) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not math.isfinite(value):
        raise ConfigError(path, f"must be a finite number, got {value!r}")
    lo_ok = lo is None or (value > lo if meta.get("lo_open") else value >= lo)
    hi_ok = hi is None or (value < hi if meta.get("hi_open") else value <= hi)
    if not (lo_ok and hi_ok):
        left = "(" if meta.get("lo_open") else "["
        right = ")" if meta.get("hi_open") else "]"
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        raise ConfigError(path, f"must be within {left}{lo}, {hi}{right}{unit}, got {value!r}")


def _coerce_scalar(path: str, tp: Any, value: Any, meta: typing.Mapping[str, Any]) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"must be an integer, got {value!r}")
        _check_range(path, value, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"must be a number, got {value!r}")
        _check_range(path, float(value), meta)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"must be a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(path, f"must be one of {', '.join(choices)}; got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # pragma: no cover


def _coerce(path: str, tp: Any, value: Any, meta: typing.Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        options = typing.get_args(tp)
        if type(None) in options and (value is None or value == "auto"):
            return None
        if str in options and isinstance(value, str):
            return _coerce_scalar(path, str, value, meta)
        number = next((o for o in options if o in (float, int)), None)
        if number is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            return _coerce_scalar(path, number, value, meta)
        allowed = []
        if number is not None:
            allowed.append(_type_name(number))
        if meta.get("choices"):
            allowed.append("one of " + ", ".join(meta["choices"]))
        if type(None) in options:
            allowed.append("auto")
        raise ConfigError(path, f"must be {' or '.join(allowed)}; got {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[int, ...]: any length
            if not isinstance(value, (list, tuple)):
                raise ConfigError(path, f"must be a list, got {value!r}")
            return tuple(_coerce_scalar(f"{path}[{i}]", args[0], v, meta) for i, v in enumerate(value))
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(path, f"must be a list of {len(args)} numbers, got {value!r}")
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
        if key not in fields:
            where = f"{path}.{key}" if path else str(key)
            raise ConfigError(where, f"unknown key; allowed here: {', '.join(fields)}")
    values = {}
    for name, f in fields.items():
        if name in data:
            where = f"{path}.{name}" if path else name
            values[name] = _coerce(where, hints[name], data[name], f.metadata)
    return cls(**values)


def _cross_checks(cfg: Config) -> None:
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


def config_from_dict(data: Any, source: str | None = None) -> Config:
    """Validate a parsed mapping into a :class:`Config`; errors name the key path."""
    try:
        cfg = _build(Config, data, "")
        _cross_checks(cfg)
    except ConfigError as exc:
        if source is not None and exc.source is None:
            raise ConfigError(exc.path, exc.problem, source) from None
        raise
    return cfg


def load_config(path: str | Path | None = None) -> Config:
    """Read a YAML file (or return the embedded default when ``path`` is None)."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("(file)", f"cannot read: {exc.strerror or exc}", str(p)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}" if mark is not None else "(file)"
        raise ConfigError(line, f"not valid YAML: {getattr(exc, 'problem', exc)}", str(p)) from None
    return config_from_dict(data, source=str(p))


def replace_in(cfg: Config, section: str, **changes: Any) -> Config:
    """Return ``cfg`` with fields of one section changed, validated like a file would be."""
    current = dataclasses.asdict(cfg)
    current[section].update(changes)
    return config_from_dict(current)
