"""What a transport needs besides the planner, read from the configuration; and the checks of
the two numbers an operator gives it (λ, the goal)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rtdpd.config import Config
from rtdpd.errors import InvalidArgument
from rtdpd.mission.consistency import consistency_settings
from rtdpd.mission.limits import max_descent_mps
from rtdpd.mission.response import Px4VelocityGains
from rtdpd.mission.telemetry import GuardSettings
from rtdpd.mission.wind import WindSettings


@dataclass(frozen=True)
class MissionSettings:
    """What the mission needs besides the planner."""

    interval_m: float
    position_kp: float  # K_pp: cross-track and final along-track hold (1/s)
    altitude_kp: float  # vertical hold (1/s)
    max_speed_mps: float
    max_climb_mps: float
    max_accel_mps2: float  # used by the emergency stopping ramp
    arrival_tolerance_m: float = 0.3
    arrival_speed_mps: float = 0.2
    setpoint_lead_s: float = 0.0  # command the planned speed this far ahead in time
    guard: GuardSettings = field(default_factory=GuardSettings)  # what telemetry is trusted
    px4: Px4VelocityGains | None = None  # lead PX4's velocity loop (None: a vehicle that tracks its set-points)
    approach_kp: float = 1.0  # (1/s) speed per metre to B where that is below the planned stop (PX4 lead only)
    handback_drift_m: float = 0.1  # hand PX4 the vehicle at B once its own hold would drift less than this
    wind: WindSettings | None = None  # learn the head wind in flight (None: the environment's only)
    max_descent_mps: float | None = None  # the altitude hold's descent cap (None: max_climb_mps); PX4 MPC_Z_VEL_MAX_DN
    handback_dwell_s: float = 2.0  # ... or once it has stayed settled at B this long

    @classmethod
    def from_config(cls, cfg: Config, controller: str | None = None) -> MissionSettings:
        """Settings for flying ``controller`` (``cfg.sim.controller`` by default; the daemon flies PX4)."""
        c = cfg.controller
        kind = cfg.sim.controller if controller is None else controller
        px4 = None
        m = cfg.mission
        tilt = cfg.px4.MPC_TILTMAX_AIR  # PX4 tilts no further in OFFBOARD: the most head wind it flies against
        wind = WindSettings(m.wind_tau_s, m.wind_step_mps, m.wind_max_mps, tilt) if m.learn_wind else None
        if kind == "px4":
            px4 = Px4VelocityGains(
                p=cfg.px4.MPC_XY_VEL_P_ACC,
                i=cfg.px4.MPC_XY_VEL_I_ACC,
                d=cfg.px4.MPC_XY_VEL_D_ACC,
                lag_s=cfg.mission.px4_lag_s,
                xy_p=cfg.px4.MPC_XY_P,
            )
        return cls(
            interval_m=cfg.planner.interval_m,
            position_kp=c.position_kp,
            altitude_kp=c.altitude_kp,
            max_speed_mps=min(c.max_speed_mps, cfg.airframe.max_velocity_mps),
            max_climb_mps=c.max_climb_mps,
            max_accel_mps2=cfg.airframe.max_accel_mps2,
            arrival_tolerance_m=cfg.mission.arrival_tolerance_m,
            arrival_speed_mps=cfg.mission.arrival_speed_mps,
            setpoint_lead_s=cfg.mission.setpoint_lead_s,
            guard=GuardSettings(
                stale_after_s=cfg.mission.stale_after_s,
                position_tolerance_m=cfg.mission.position_tolerance_m,
                position_tolerance_growth_mps=cfg.mission.position_tolerance_growth_mps,
                frozen_after_m=cfg.mission.frozen_after_m,
                consistency=consistency_settings(cfg),
            ),
            px4=px4,
            approach_kp=cfg.mission.approach_kp,
            handback_drift_m=cfg.mission.handback_drift_m,
            wind=wind,
            max_descent_mps=max_descent_mps(cfg) if kind == "px4" else None,  # PX4 clamps descent; the paper not
            handback_dwell_s=cfg.mission.handback_dwell_s,
        )


def check_lambda(lam: float) -> None:
    if not (isinstance(lam, (int, float)) and math.isfinite(lam) and 0.0 <= lam <= 1.0):
        raise InvalidArgument(f"lambda must be a number within [0, 1], got {lam!r}")


def check_goal(goal: tuple[float, float]) -> None:
    if len(goal) != 2 or not all(isinstance(g, (int, float)) and math.isfinite(g) for g in goal):
        raise InvalidArgument(f"goal must be two finite numbers (metres north, east), got {goal!r}")
