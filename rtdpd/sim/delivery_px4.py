"""PX4's own flight modes for a simulated delivery, as the test vehicle flies them
(rtdpd/sim/vehicle: Takeoff climbs at MPC_TKO_SPEED and switches to Hold at the altitude; Hold
holds the point where it began; Land descends at MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1 and at
MPC_LAND_SPEED below MPC_LAND_ALT2 and disarms COM_DISARM_LAND after touching down; Offboard
flies the newest set-point). Heights are above the simulator's ground (:class:`Ground`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtdpd.config import Config
from rtdpd.mission import Setpoint
from rtdpd.sim.faults import LAND_ALT1_M, LAND_ALT2_M, Ground

#: PX4's COM_DISARM_LAND default (s on the ground before it disarms after a landing).
DISARM_LAND_S = 2.0

Vec3 = tuple[float, float, float]
_NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass
class Px4Modes:
    """The navigation state of the simulated PX4 and the (position, velocity) set-point it flies."""

    cfg: Config
    ground: Ground
    mode: str = "hold"  # "hold", "takeoff", "offboard", "land", "disarmed"
    armed: bool = True
    target_ned: Vec3 = _NAN3
    takeoff_down_m: float = math.nan
    offboard_sp: Setpoint | None = None
    landed_since_s: float | None = None
    at_rest_s: float | None = None  # in Hold: first at rest (the end of a hand-back in Hold)

    def set_mode(self, mode: str, ned: Vec3) -> None:
        if mode in ("hold", "land"):
            self.target_ned = ned
            self.at_rest_s = None
        self.mode = mode

    def takeoff(self, altitude_m: float, ned: Vec3) -> None:
        """Arm and Takeoff to ``altitude_m`` above the ground."""
        self.armed = True
        self.takeoff_down_m = -(self.ground.z_m + altitude_m)
        self.target_ned = ned
        self.mode = "takeoff"

    def command(self, t_s: float, ned: Vec3, v_ned: Vec3) -> tuple[Vec3, Vec3, float, str | None]:
        """(position, velocity, yaw rad) set-point now, and the mode switch PX4 made itself (or None)."""
        d = ned[2]
        tn, te, _ = self.target_ned
        px4 = self.cfg.px4
        if self.mode == "offboard" and self.offboard_sp is not None:
            sp = self.offboard_sp
            return sp.position_ned_m or _NAN3, sp.velocity_ned_mps, math.radians(sp.yaw_deg), None
        if self.mode == "takeoff":
            switched = None
            if d <= self.takeoff_down_m + 0.1:
                self.set_mode("hold", (tn, te, self.takeoff_down_m))
                switched = "hold"
            if d > self.takeoff_down_m + 0.05:
                return (tn, te, math.nan), (math.nan, math.nan, -px4.MPC_TKO_SPEED), 0.0, switched
            return (tn, te, self.takeoff_down_m), _NAN3, 0.0, switched
        if self.mode == "land":
            return (
                (tn, te, math.nan),
                (math.nan, math.nan, self._land_speed(-d - self.ground.z_m)),
                0.0,
                self._landed(t_s),
            )
        if self.mode == "hold" and self.at_rest_s is None and math.hypot(v_ned[0], v_ned[1]) < 0.2:
            self.at_rest_s = t_s
        return self.target_ned, _NAN3, 0.0, None

    def _land_speed(self, height_m: float) -> float:
        fast, slow = self.cfg.px4.MPC_Z_VEL_MAX_DN, self.cfg.px4.MPC_LAND_SPEED
        frac = min(1.0, max(0.0, (height_m - LAND_ALT2_M) / (LAND_ALT1_M - LAND_ALT2_M)))
        return slow + (fast - slow) * frac

    def _landed(self, t_s: float) -> str | None:
        if not self.ground.landed:
            self.landed_since_s = None
            return None
        if self.landed_since_s is None:
            self.landed_since_s = t_s
        if t_s - self.landed_since_s >= DISARM_LAND_S:
            self.armed, self.mode = False, "disarmed"
            return "disarmed"
        return None
