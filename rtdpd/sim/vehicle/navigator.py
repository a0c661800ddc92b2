"""What each navigation state flies, as PX4's position control on plain set-points.

OFFBOARD set-points go to PX4's loops (:mod:`rtdpd.sim.px4_control`) unsmoothed, as in PX4's
source; Take-off climbs at MPC_TKO_SPEED to its altitude, then Hold; Land descends as PX4 (fast above
MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2) and disarms COM_DISARM_LAND after touchdown;
Return flies home level at MPC_XY_CRUISE, then Land; Hold and the manual-style states hold position.
Not modelled: the auto modes' trajectory generator (MPC_ACC_HOR, MPC_JERK_AUTO: Hold entered at
speed brakes harder than PX4's) and Return's climb.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rtdpd.sim.vehicle.px4 import Mode

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.vehicle import TestVehicle

Vec3 = tuple[float, float, float]
TYPE_MASK_VELOCITY = 0x09C7  # MAVSDK set_velocity_ned
TYPE_MASK_POSITION_VELOCITY = 0x09C0  # MAVSDK set_position_velocity_ned
IGNORE_POSITION = 0x0007
IGNORE_VELOCITY = 0x0038
_NAN3 = (math.nan, math.nan, math.nan)


class Navigator:
    """One control period of the current mode: position and velocity set-points for PX4's loops."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.v = vehicle

    def fly_mode(self, dt: float) -> None:
        v = self.v
        if v.landed:
            v._ctrl.reset()  # PX4 clears the velocity integrator on the ground
        if v.mode is Mode.OFFBOARD and v._offboard.setpoint is not None:
            self.fly(*self.offboard_setpoint(), dt)
        elif v.mode is Mode.TAKEOFF:
            self._takeoff(dt)
        elif v.mode is Mode.LAND:
            self._land(dt)
        elif v.mode is Mode.RTL:
            self._return(dt)
        elif v.mode is Mode.TERMINATION:
            v.commander.disarm("flight termination")
        else:  # HOLD, POSCTL and the other position-holding states
            self.fly(v._target_ned, _NAN3, dt)

    def _takeoff(self, dt: float) -> None:
        v = self.v
        _, _, d = v._hex.ned_position()
        tn, te, _ = v._target_ned
        if d > v._takeoff_alt_down + 0.05:
            self.fly((tn, te, math.nan), (math.nan, math.nan, -float(v.params["MPC_TKO_SPEED"].value)), dt)
        else:
            self.fly((tn, te, v._takeoff_alt_down), _NAN3, dt)
        if d <= v._takeoff_alt_down + 0.1:
            v.commander.set_mode(Mode.HOLD, "takeoff altitude reached")

    def _land(self, dt: float) -> None:
        v = self.v
        _, _, d = v._hex.ned_position()
        tn, te, _ = v._target_ned
        self.fly((tn, te, math.nan), (math.nan, math.nan, self.land_speed(-d)), dt)
        since = v._landed_since
        if v.landed and since is not None and v.sim_s - since >= float(v.params["COM_DISARM_LAND"].value):
            v.commander.disarm("landed")

    def _return(self, dt: float) -> None:
        """Home at MPC_XY_CRUISE, level (Return's climb is not modelled), then Land."""
        v = self.v
        n, e, _ = v._hex.ned_position()
        dist = math.hypot(n, e)
        speed = min(float(v.params["MPC_XY_CRUISE"].value), float(v.params["MPC_XY_P"].value) * dist)
        vn, ve = (-n / dist * speed, -e / dist * speed) if dist > 1e-6 else (0.0, 0.0)
        self.fly((math.nan, math.nan, v._target_ned[2]), (vn, ve, math.nan), dt)
        if dist < 0.5:
            v.commander.set_mode(Mode.LAND, "home reached")

    def fly(self, pos_sp: Vec3, vel_sp: Vec3, dt: float) -> None:
        v = self.v
        sp = v._offboard.setpoint
        yaw = sp.yaw_rad if v.mode is Mode.OFFBOARD and sp is not None else 0.0
        pos_sp = v.estimator.to_true(pos_sp)  # position set-points are in the estimate's frame
        v._ctrl.update(v._hex, pos_sp, vel_sp, yaw if math.isfinite(yaw) else 0.0, dt)

    def land_speed(self, height_m: float) -> float:
        """PX4's descent: MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2."""
        p = self.v.params
        fast, slow = float(p["MPC_Z_VEL_MAX_DN"].value), float(p["MPC_LAND_SPEED"].value)
        hi, lo = float(p["MPC_LAND_ALT1"].value), float(p["MPC_LAND_ALT2"].value)
        if height_m >= hi:
            return fast
        if height_m <= lo:
            return slow
        return slow + (fast - slow) * (height_m - lo) / (hi - lo)

    def offboard_setpoint(self) -> tuple[Vec3, Vec3]:
        """(position, velocity) of the newest SET_POSITION_TARGET_LOCAL_NED as PX4's trajectory set-point:
        NaN where the type mask ignores a field (PX4's position control then leaves it to the other)."""
        sp = self.v._offboard.setpoint
        assert sp is not None
        pos = _NAN3 if sp.type_mask & IGNORE_POSITION else sp.position_ned_m
        vel = _NAN3 if sp.type_mask & IGNORE_VELOCITY else sp.velocity_ned_mps
        if all(not math.isfinite(x) for x in pos + vel):
            vel = (0.0, 0.0, 0.0)
        return pos, vel
