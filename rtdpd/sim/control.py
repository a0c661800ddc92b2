"""The flight controller a simulated airframe flies with: PX4's (``sim.controller: px4``) or
the paper's Table 1 cascade (``paper``), behind one interface so the simulator and the test
vehicle drive either the same way.

Set-points are PX4 trajectory set-points: position and velocity in NED, NaN where a
component is not controlled, and yaw (rad, NED).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from rtdpd.config import Config
from rtdpd.sim.px4_control import Px4Control, Px4Gains


class FlightControl(Protocol):
    def update(
        self,
        veh: Any,
        pos_sp_ned: tuple[float, float, float],
        vel_sp_ned: tuple[float, float, float],
        yaw_sp_ned_rad: float,
        dt: float,
    ) -> None: ...

    def attitude(self, veh: Any, dt: float) -> None: ...

    def reset(self) -> None: ...


class PaperControl:
    """Section 3.1's cascade with Table 1's gains (the airframe's own loops), position by K_pp."""

    def update(
        self,
        veh: Any,
        pos_sp_ned: tuple[float, float, float],
        vel_sp_ned: tuple[float, float, float],
        yaw_sp_ned_rad: float,
        dt: float,
    ) -> None:
        n, e, d = veh.ned_position()
        p = veh.p
        gains = (p.kpp, p.kpp, p.kpz)
        here = (n, e, d)
        v = []
        for i in range(3):
            vi = vel_sp_ned[i] if math.isfinite(vel_sp_ned[i]) else 0.0
            if math.isfinite(pos_sp_ned[i]):
                vi += gains[i] * (pos_sp_ned[i] - here[i])
            v.append(vi)
        veh.velocity_control((v[0], v[1], v[2]), dt, -yaw_sp_ned_rad)

    def attitude(self, veh: Any, dt: float) -> None:
        veh.attitude_control()

    def reset(self) -> None:
        return None


def make_control(cfg: Config, veh: Any, kind: str | None = None) -> FlightControl:
    """The controller ``kind`` (default ``cfg.sim.controller``) for the airframe ``veh``."""
    kind = cfg.sim.controller if kind is None else kind
    if kind == "paper":
        return PaperControl()
    p = veh.p
    return Px4Control(Px4Gains.from_params(cfg.px4), p.mass_kg, p.max_total_thrust_n, (p.ix, p.iy, p.iz))
