"""PX4's flight limits, and the plan and set-points kept within them.

What PX4 v1.15 does with an OFFBOARD velocity set-point (``mc_pos_control``): the horizontal
set-point is constrained to MPC_XY_VEL_MAX (``ControlMath::constrainXY``, the position
correction first), the vertical one to MPC_Z_VEL_MAX_UP / _DN, and the tilt the velocity loop
may ask for to MPC_TILTMAX_AIR. Nothing else: MPC_ACC_HOR, MPC_ACC_HOR_MAX, MPC_JERK_AUTO and
MPC_JERK_MAX shape PX4's own Auto, Goto and manual set-points, never an offboard one. A plan
faster than MPC_XY_VEL_MAX is therefore flown at that speed by PX4 while the mission's copy of
PX4's velocity integrator believes the faster set-point went through (on the test vehicle with
MPC_XY_VEL_MAX 6: 0.73 m past B, no warning).

So the daemon reads these parameters when it connects (the config's ``px4:`` section is the
fallback, with a warning), and :func:`bound_config` lowers the configuration the planner and
the mission are built from:

- the speed grid (``planner.v_max_mps``) and the set-point cap (``controller.max_speed_mps``)
  to MPC_XY_VEL_MAX;
- the planner's acceleration (``airframe.max_accel_mps2``) to MPC_ACC_HOR (and MPC_ACC_HOR_MAX,
  whichever is lower): PX4 does not apply it in OFFBOARD, but it is the acceleration the user
  set for autonomous flight, so the daemon keeps to it itself;
- the planner's tilt (``airframe.max_tilt_deg``) to MPC_TILTMAX_AIR;
- the altitude hold's climb and descent (``controller.max_climb_mps``, the mission's descent
  cap) to MPC_Z_VEL_MAX_UP and MPC_Z_VEL_MAX_DN.

MPC_JERK_AUTO / MPC_JERK_MAX are read and reported; OFFBOARD does not use them (the mission's
own smoothing is :mod:`rtdpd.mission.reference`). Each limit that binds is a :class:`Binding`
that ``rtdpd plan`` and ``rtdpd status`` print ("speed capped at 6.0 m/s by MPC_XY_VEL_MAX").
Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rtdpd.config import Config, Px4Config

#: The parameters read at connect, with PX4 v1.15's own ranges: a value outside is not believed.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "MPC_XY_VEL_MAX": (0.5, 20.0),  # PX4 allows 0; a vehicle that may not move cannot transport
    "MPC_ACC_HOR": (2.0, 15.0),
    "MPC_ACC_HOR_MAX": (2.0, 15.0),
    "MPC_JERK_AUTO": (1.0, 80.0),
    "MPC_JERK_MAX": (0.5, 500.0),
    "MPC_TILTMAX_AIR": (20.0, 89.0),
    "MPC_Z_VEL_MAX_UP": (0.5, 8.0),
    "MPC_Z_VEL_MAX_DN": (0.5, 4.0),
}
PARAMS = tuple(PARAM_RANGES)
#: PX4 v1.15's defaults of those the ``px4:`` section does not hold (the test vehicle serves these).
PX4_DEFAULTS = {"MPC_ACC_HOR_MAX": 5.0, "MPC_JERK_AUTO": 4.0, "MPC_JERK_MAX": 8.0}


def _configured(px4: Px4Config, name: str) -> float:
    return float(getattr(px4, name, PX4_DEFAULTS.get(name, math.nan)))


@dataclass(frozen=True)
class Px4Limits:
    """The limits, by PX4's names; ``source`` says for each whether the autopilot gave it."""

    values: Mapping[str, float]
    source: Mapping[str, str]  # name -> "autopilot" or "config"

    @classmethod
    def from_config(cls, px4: Px4Config) -> Px4Limits:
        """The ``px4:`` section's values (``rtdpd plan`` and ``simulate``: the vehicle they model)."""
        return cls({n: _configured(px4, n) for n in PARAMS}, {n: "config" for n in PARAMS})

    @classmethod
    def from_autopilot(cls, got: Mapping[str, float], fallback: Px4Config) -> tuple[Px4Limits, list[str]]:
        """What the autopilot answered, the config's value for each that it did not (or answered
        implausibly); the second element names those, for the warning."""
        values: dict[str, float] = {}
        source: dict[str, str] = {}
        missing: list[str] = []
        for name, (lo, hi) in PARAM_RANGES.items():
            v = got.get(name)
            if v is not None and math.isfinite(v) and lo <= v <= hi:
                values[name], source[name] = float(v), "autopilot"
            else:
                values[name], source[name] = _configured(fallback, name), "config"
                missing.append(name if v is None else f"{name} (read {v:g}, outside {lo:g}..{hi:g})")
        return cls(values, source), missing

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def to_json(self) -> dict[str, object]:
        return {"values": dict(self.values), "source": dict(self.source)}


@dataclass(frozen=True)
class Binding:
    """One configured figure lowered to a PX4 limit."""

    what: str  # "speed", "acceleration", "tilt", "climb", "descent"
    value: float
    unit: str
    param: str
    configured: float
    key: str  # the config key it lowered

    @property
    def text(self) -> str:
        return f"{self.what} capped at {self.value:.1f} {self.unit} by {self.param}"

    def to_json(self) -> dict[str, object]:
        return {**dataclasses.asdict(self), "text": self.text}


def bound_config(cfg: Config, limits: Px4Limits) -> tuple[Config, list[Binding]]:
    """``cfg`` with its flight figures lowered to PX4's limits, and what was lowered.

    The ``px4:`` section takes the limits' values too, so everything built from the result
    (planner, mission, battery prediction, return leg) sees the autopilot's figures.
    """
    out: list[Binding] = []

    def lower(what: str, unit: str, key: str, configured: float, param: str, value: float) -> float:
        if value < configured - 1e-9:
            out.append(Binding(what, value, unit, param, configured, key))
            return value
        return configured

    a, c, p = cfg.airframe, cfg.controller, cfg.planner
    vmax = limits["MPC_XY_VEL_MAX"]
    acc_param = "MPC_ACC_HOR" if limits["MPC_ACC_HOR"] <= limits["MPC_ACC_HOR_MAX"] else "MPC_ACC_HOR_MAX"
    planner = dataclasses.replace(
        p, v_max_mps=lower("speed", "m/s", "planner.v_max_mps", p.v_max_mps, "MPC_XY_VEL_MAX", vmax)
    )
    airframe = dataclasses.replace(
        a,
        max_accel_mps2=lower(
            "acceleration", "m/s^2", "airframe.max_accel_mps2", a.max_accel_mps2, acc_param, limits[acc_param]
        ),
        max_tilt_deg=lower(
            "tilt", "deg", "airframe.max_tilt_deg", a.max_tilt_deg, "MPC_TILTMAX_AIR", limits["MPC_TILTMAX_AIR"]
        ),
    )
    before = len(out)
    max_speed = lower("set-point speed", "m/s", "controller.max_speed_mps", c.max_speed_mps, "MPC_XY_VEL_MAX", vmax)
    if len(out) > before and any(b.param == "MPC_XY_VEL_MAX" for b in out[:before]):
        out.pop()  # one line for MPC_XY_VEL_MAX: the speed's
    controller = dataclasses.replace(
        c,
        max_speed_mps=max_speed,
        max_climb_mps=lower(
            "climb", "m/s", "controller.max_climb_mps", c.max_climb_mps, "MPC_Z_VEL_MAX_UP", limits["MPC_Z_VEL_MAX_UP"]
        ),
    )
    values: dict[str, Any] = {n: limits[n] for n in PARAMS if hasattr(cfg.px4, n)}
    px4 = dataclasses.replace(cfg.px4, **values)
    bound = dataclasses.replace(cfg, planner=planner, airframe=airframe, controller=controller, px4=px4)
    return bound, out


def max_descent_mps(cfg: Config) -> float:
    """The altitude hold's fastest descent: the climb cap, and PX4's MPC_Z_VEL_MAX_DN."""
    return min(cfg.controller.max_climb_mps, float(cfg.px4.MPC_Z_VEL_MAX_DN))


def binding_texts(bindings: list[Binding], top_speed_mps: float | None = None, dv_mps: float = 0.1) -> list[str]:
    """What ``rtdpd plan`` and ``status`` say; with the plan's top speed, whether it flies at the cap."""
    out = []
    for b in bindings:
        text = b.text
        if b.what == "speed" and top_speed_mps is not None:
            reached = top_speed_mps >= b.value - 0.5 * dv_mps
            below = f" (the plan's top speed {top_speed_mps:.1f} m/s is below it)"
            text += " (the plan flies at it)" if reached else below
        out.append(text)
    return out
