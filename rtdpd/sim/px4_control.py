"""PX4 v1.15's multicopter position, velocity and attitude control, for the simulator.

What a PX4 flies when it is sent OFFBOARD velocity or position + velocity set-points
(``mc_pos_control``'s ``PositionControl``, in the order its source runs it):

- position P loop, MPC_XY_P / MPC_Z_P; the horizontal velocity limit MPC_XY_VEL_MAX gives the
  position correction priority over the feed-forward (``ControlMath::constrainXY``), the
  vertical one is MPC_Z_VEL_MAX_UP / _DN;
- velocity PID, MPC_XY_VEL_P/I/D_ACC and MPC_Z_VEL_P/I/D_ACC, D on the measured acceleration
  (the velocity's difference low-passed at MPC_VELD_LP; MPC_VEL_LP filters the velocity when
  set); no drag feed-forward: the slow integrator takes up drag, which is why PX4 lags its
  set-points and keeps moving after a stop;
- acceleration → thrust through the hover thrust (MPC_THR_HOVER, or the hover thrust
  estimator's converged value with MPC_USE_HTE), tilt limited to MPC_TILTMAX_AIR with the
  horizontal and vertical accelerations decoupled (MPC_ACC_DECOUPLE's default);
- vertical thrust first within MPC_THR_MIN..MPC_THR_MAX keeping MPC_THR_XY_MARG for the
  horizontal; vertical anti-windup by clamping, horizontal by tracking (``arw_gain = 2/P``);
- attitude: P on the angle error (MC_ROLL_P, MC_PITCH_P, MC_YAW_P) into rate limits
  (MC_*RATE_MAX). PX4's rate PID works in normalised torque through its actuator
  effectiveness, which we do not model: the rate loop here is a first-order response with
  bandwidth :data:`RATE_LOOP_BANDWIDTH_RAD_S`, whose torque the airframe's mixer produces.

Set-points follow PX4's trajectory_setpoint: NaN in a component means "not controlled",
so ``pos_sp`` NaN and ``vel_sp`` given is OFFBOARD velocity control. Work is in NED, as PX4;
the airframe state is x north, y west, z up (see :mod:`rtdpd.sim.multirotor`).
Plain floats: the loops run at 100-250 Hz inside a simulation that must run far faster than
real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from rtdpd.config import Px4Config
from rtdpd.physics.atmosphere import G0

#: Bandwidth of the modelled rate loop (rad/s): PX4's default rate gains on a small
#: multirotor settle a rate step in about 0.1 s.
RATE_LOOP_BANDWIDTH_RAD_S = 25.0
_NAN = math.nan


class Airframe(Protocol):
    """What the controllers need of the simulated airframe."""

    s: list[float]

    def apply_wrench(self, thrust_n: float, roll_nm: float, pitch_nm: float, yaw_nm: float) -> None: ...


@dataclass(frozen=True)
class Px4Gains:
    """The parameters :class:`Px4Control` runs on, in SI units (radians, not degrees)."""

    xy_p: float
    z_p: float
    xy_vel_p: float
    xy_vel_i: float
    xy_vel_d: float
    z_vel_p: float
    z_vel_i: float
    z_vel_d: float
    vel_max_xy: float
    vel_max_up: float
    vel_max_down: float
    tilt_max: float
    thr_hover: float
    use_hte: bool
    thr_min: float
    thr_max: float
    thr_xy_margin: float
    vel_lp_hz: float
    veld_lp_hz: float
    roll_p: float
    pitch_p: float
    yaw_p: float
    roll_rate_max: float
    pitch_rate_max: float
    yaw_rate_max: float

    @classmethod
    def from_params(cls, p: Px4Config | Any) -> Px4Gains:
        """From a :class:`Px4Config` or anything with PX4 parameter names as attributes."""
        return cls(
            xy_p=float(p.MPC_XY_P),
            z_p=float(p.MPC_Z_P),
            xy_vel_p=float(p.MPC_XY_VEL_P_ACC),
            xy_vel_i=float(p.MPC_XY_VEL_I_ACC),
            xy_vel_d=float(p.MPC_XY_VEL_D_ACC),
            z_vel_p=float(p.MPC_Z_VEL_P_ACC),
            z_vel_i=float(p.MPC_Z_VEL_I_ACC),
            z_vel_d=float(p.MPC_Z_VEL_D_ACC),
            vel_max_xy=float(p.MPC_XY_VEL_MAX),
            vel_max_up=float(p.MPC_Z_VEL_MAX_UP),
            vel_max_down=float(p.MPC_Z_VEL_MAX_DN),
            tilt_max=math.radians(float(p.MPC_TILTMAX_AIR)),
            thr_hover=float(p.MPC_THR_HOVER),
            use_hte=bool(int(p.MPC_USE_HTE)),
            thr_min=max(float(p.MPC_THR_MIN), 1e-3),
            thr_max=float(p.MPC_THR_MAX),
            thr_xy_margin=float(p.MPC_THR_XY_MARG),
            vel_lp_hz=float(p.MPC_VEL_LP),
            veld_lp_hz=float(p.MPC_VELD_LP),
            roll_p=float(p.MC_ROLL_P),
            pitch_p=float(p.MC_PITCH_P),
            yaw_p=float(p.MC_YAW_P),
            roll_rate_max=math.radians(float(p.MC_ROLLRATE_MAX)),
            pitch_rate_max=math.radians(float(p.MC_PITCHRATE_MAX)),
            yaw_rate_max=math.radians(float(p.MC_YAWRATE_MAX)),
        )


def _lp_alpha(cutoff_hz: float, dt: float) -> float:
    """Weight of the new sample in a first-order low pass (1 = no filter, PX4's 0 Hz)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


def constrain_xy(v0: tuple[float, float], v1: tuple[float, float], vmax: float) -> tuple[float, float]:
    """``ControlMath::constrainXY``: v0 + v1 limited to ``vmax``, keeping as much of v0 as fits."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(*v0)
    if n0 >= vmax:
        return v0[0] / n0 * vmax, v0[1] / n0 * vmax
    if math.hypot(v1[0] - v0[0], v1[1] - v0[1]) < 1e-3:
        return v0[0] / n0 * vmax, v0[1] / n0 * vmax
    n1 = math.hypot(*v1)
    if n0 < 1e-3:
        return v1[0] / n1 * vmax, v1[1] / n1 * vmax
    ux, uy = v1[0] / n1, v1[1] / n1
    m = ux * v0[0] + uy * v0[1]
    c = n0 * n0 - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return v0[0] + ux * s, v0[1] + uy * s


def limit_tilt(bx: float, by: float, bz: float, max_angle: float) -> tuple[float, float, float]:
    """``ControlMath::limitTilt`` of a unit body-z vector against world z (NED down)."""
    dot = max(-1.0, min(1.0, bz))
    angle = min(math.acos(dot), max_angle)
    rx, ry = bx, by  # rejection of body z from world z
    rn = math.hypot(rx, ry)
    if rn * rn < 1e-12:
        rx, ry, rn = 1.0, 0.0, 1.0
    s = math.sin(angle)
    return s * rx / rn, s * ry / rn, math.cos(angle)


class Px4Control:
    """PX4's cascade flying one simulated airframe; one instance per vehicle (it holds state)."""

    def __init__(self, gains: Px4Gains, mass_kg: float, max_thrust_n: float, inertia_kgm2: tuple[float, ...]) -> None:
        self.g = gains
        self.mass_kg = mass_kg
        self.max_thrust_n = max_thrust_n
        self.inertia = tuple(inertia_kgm2)
        self.vel_int = [0.0, 0.0, 0.0]  # PX4's _vel_int (m/s^2, NED)
        self._vel_f: list[float] | None = None  # velocity after MPC_VEL_LP
        self._acc_f = [0.0, 0.0, 0.0]  # velocity derivative after MPC_VELD_LP
        self.thrust_sp_ned = (0.0, 0.0, -self.hover_thrust)  # normalised, PX4's _thr_sp
        self.att_sp = (0.0, 0.0, 0.0)  # φ, θ, ψ set-points in the airframe's frame (rad)
        self.collective_n = mass_kg * G0
        self.vel_sp_ned = (0.0, 0.0, 0.0)  # after the position loop and limits (for logs)

    def set_gains(self, gains: Px4Gains) -> None:
        """New parameters (a PARAM_SET); the controller's state carries on, as in PX4."""
        self.g = gains

    def reset(self) -> None:
        """Position control switched off (disarmed, landed): PX4 clears the integrator."""
        self.vel_int = [0.0, 0.0, 0.0]
        self._vel_f = None
        self._acc_f = [0.0, 0.0, 0.0]

    @property
    def hover_thrust(self) -> float:
        """The hover thrust PX4 flies with: the estimator's converged value, or MPC_THR_HOVER."""
        if self.g.use_hte:
            return max(0.05, min(0.9, self.mass_kg * G0 / self.max_thrust_n))
        return max(0.05, min(0.9, self.g.thr_hover))

    # ------------------------------------------------------------------ position/velocity

    def update(
        self,
        veh: Airframe,
        pos_sp_ned: tuple[float, float, float],
        vel_sp_ned: tuple[float, float, float],
        yaw_sp_ned_rad: float,
        dt: float,
    ) -> None:
        """One position-control period: set-points (NaN = not controlled) → thrust and attitude set-points."""
        g = self.g
        s = veh.s
        pos = (s[0], -s[1], -s[2])
        vel, acc = self._filtered_velocity((s[3], -s[4], -s[5]), dt)
        vsp = self._velocity_setpoint(pos, pos_sp_ned, vel_sp_ned)

        # Velocity PID.
        vi = self.vel_int
        vi[2] = max(-G0, min(G0, vi[2]))
        err = [vsp[i] - vel[i] for i in range(3)]
        kp = (g.xy_vel_p, g.xy_vel_p, g.z_vel_p)
        ki = (g.xy_vel_i, g.xy_vel_i, g.z_vel_i)
        kd = (g.xy_vel_d, g.xy_vel_d, g.z_vel_d)
        acc_sp = [err[i] * kp[i] + vi[i] - acc[i] * kd[i] for i in range(3)]

        # Acceleration → thrust (decoupled: body z from the horizontal demand against g).
        hover = self.hover_thrust
        n = math.sqrt(acc_sp[0] ** 2 + acc_sp[1] ** 2 + G0 * G0)
        bx, by, bz = limit_tilt(-acc_sp[0] / n, -acc_sp[1] / n, G0 / n, g.tilt_max)
        thrust_ned_z = acc_sp[2] * (hover / G0) - hover
        collective = min(thrust_ned_z / bz, -g.thr_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective

        # Vertical anti-windup, then vertical-first saturation with a horizontal margin.
        if (tz >= -g.thr_min and err[2] >= 0.0) or (tz <= -g.thr_max and err[2] <= 0.0):
            err[2] = 0.0
        txy = math.hypot(tx, ty)
        tmax2 = g.thr_max * g.thr_max
        alloc_xy = min(txy, g.thr_xy_margin)
        tz = max(tz, -math.sqrt(max(0.0, tmax2 - alloc_xy * alloc_xy)))
        txy_max = math.sqrt(max(0.0, tmax2 - tz * tz))
        if txy > txy_max:
            tx, ty = tx / txy * txy_max, ty / txy * txy_max

        # Horizontal tracking anti-windup: only while the produced acceleration falls short.
        ax_p, ay_p = tx * (G0 / hover), ty * (G0 / hover)
        if acc_sp[0] ** 2 + acc_sp[1] ** 2 > ax_p * ax_p + ay_p * ay_p:
            arw = 2.0 / g.xy_vel_p
            err[0] -= arw * (acc_sp[0] - ax_p)
            err[1] -= arw * (acc_sp[1] - ay_p)
        for i in range(3):
            vi[i] += err[i] * ki[i] * dt
        self.thrust_sp_ned = (tx, ty, tz)
        self._attitude_setpoint(tx, ty, tz, yaw_sp_ned_rad)

    def _filtered_velocity(self, vel_raw: tuple[float, float, float], dt: float) -> tuple[list[float], list[float]]:
        """PX4's MPC_VEL_LP on the velocity and MPC_VELD_LP on its derivative (state kept)."""
        g = self.g
        a_v = _lp_alpha(g.vel_lp_hz, dt)
        prev = self._vel_f
        if prev is None:
            prev = list(vel_raw)
        vel = [prev[i] + a_v * (vel_raw[i] - prev[i]) for i in range(3)]
        a_d = _lp_alpha(g.veld_lp_hz, dt)
        acc = self._acc_f
        for i in range(3):
            acc[i] += a_d * ((vel[i] - prev[i]) / dt - acc[i])
        self._vel_f = vel
        return vel, acc

    def _velocity_setpoint(
        self,
        pos: tuple[float, float, float],
        pos_sp_ned: tuple[float, float, float],
        vel_sp_ned: tuple[float, float, float],
    ) -> list[float]:
        """The position P loop; NaN components of either set-point give way to the other; PX4's limits."""
        g = self.g
        gains_p = (g.xy_p, g.xy_p, g.z_p)
        vsp = list(vel_sp_ned)
        vpos = [0.0, 0.0, 0.0]
        for i in range(3):
            corr = (pos_sp_ned[i] - pos[i]) * gains_p[i]
            if math.isfinite(corr):
                vpos[i] = corr
                vsp[i] = vsp[i] + corr if math.isfinite(vsp[i]) else corr
        if math.isfinite(vsp[0]) and math.isfinite(vsp[1]):
            vsp[0], vsp[1] = constrain_xy((vpos[0], vpos[1]), (vsp[0] - vpos[0], vsp[1] - vpos[1]), g.vel_max_xy)
        else:
            vsp[0] = vsp[1] = 0.0  # no horizontal set-point at all: brake (PX4's failsafe set-point)
        if not math.isfinite(vsp[2]):
            vsp[2] = 0.0
        vsp[2] = max(-g.vel_max_up, min(g.vel_max_down, vsp[2]))
        self.vel_sp_ned = (vsp[0], vsp[1], vsp[2])
        return vsp

    def _attitude_setpoint(self, tx: float, ty: float, tz: float, yaw_sp_ned_rad: float) -> None:
        """Thrust vector + yaw → attitude set-point, in the airframe's x-north/y-west/z-up frame."""
        mag = math.sqrt(tx * tx + ty * ty + tz * tz)
        self.collective_n = mag * self.max_thrust_n
        fx, fy, fz = tx / mag, -ty / mag, -tz / mag  # thrust direction
        psi_sp = -yaw_sp_ned_rad
        c, sn = math.cos(psi_sp), math.sin(psi_sp)
        fx_y = c * fx + sn * fy  # in the yaw frame
        fy_y = -sn * fx + c * fy
        self.att_sp = (math.asin(max(-1.0, min(1.0, -fy_y))), math.atan2(fx_y, fz), psi_sp)

    # ------------------------------------------------------------------ attitude

    def attitude(self, veh: Airframe, dt: float) -> None:
        """One attitude period: angle P into rate limits, first-order rate loop → wrench."""
        g = self.g
        s = veh.s
        phi, th, psi, p, q, r = s[6], s[7], s[8], s[9], s[10], s[11]
        ph_sp, th_sp, psi_sp = self.att_sp
        e_psi = (psi_sp - psi + math.pi) % (2.0 * math.pi) - math.pi
        rp = max(-g.roll_rate_max, min(g.roll_rate_max, g.roll_p * (ph_sp - phi)))
        rq = max(-g.pitch_rate_max, min(g.pitch_rate_max, g.pitch_p * (th_sp - th)))
        rr = max(-g.yaw_rate_max, min(g.yaw_rate_max, g.yaw_p * e_psi))
        w = RATE_LOOP_BANDWIDTH_RAD_S
        ix, iy, iz = self.inertia
        veh.apply_wrench(self.collective_n, ix * w * (rp - p), iy * w * (rq - q), iz * w * (rr - r))
