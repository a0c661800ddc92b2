"""The 6-DOF multirotor of Eqs. 8-13 and the cascaded controllers of Section 3.1.

Frame of the equations: x north, y west, z up (so that positive pitch θ accelerates +x and
positive roll φ accelerates −y, as Eqs. 8-9 are written); Euler rates are the rotational
state, as in Eqs. 11-13. Body axes at zero attitude are x forward (north), y left (west),
z up. Everything that leaves this module is NED (north, east, down).

The paper writes T, u₁…u₄ for its six rotors. Here they are sums over a rotor layout
(:mod:`rtdpd.sim.rotors`): PX4's standard X and + frames for 4, 6 and 8 rotors, and the
paper's own six-rotor numbering, so that other airframes fly the same equations. The
mixer is the pseudo-inverse of the allocation matrix built from the layout, as PX4's
control allocation does it (:meth:`Multirotor.apply_wrench`).

The integrator is classic RK4 at a fixed step (≤ 2 ms) with the rotor speeds held over the
step. It is written with plain floats: for a 12-element state that is several times
faster than numpy, and the simulator has to run a 250 m transport well over 50× real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtdpd.config import Config
from rtdpd.errors import InvalidArgument
from rtdpd.physics.atmosphere import G0, air_density
from rtdpd.physics.wind import wind_speed_at
from rtdpd.sim.rotors import CCW, CW, LAYOUTS, Rotor, allocation_matrix, mixer_inverse, rotor_layout, rotor_sums

__all__ = [
    "CCW",
    "CW",
    "LAYOUTS",
    "Environment6Dof",
    "Multirotor",
    "MultirotorParams",
    "Rotor",
    "allocation_matrix",
    "mixer_inverse",
    "rotor_layout",
    "rotor_sums",
    "thrust_ratio_scalar",
]


@dataclass(frozen=True)
class MultirotorParams:
    """Everything the dynamics and controllers need, as plain floats."""

    mass_kg: float
    rotor_count: int
    geometry: str
    ix: float
    iy: float
    iz: float
    arm_m: float
    k_b: float
    k_t: float
    j_rotor: float
    omega_max: float
    power_coefficient: float
    power_exponent: float
    disc_area_m2: float
    max_thrust_ratio: float
    frame_cd_front: float  # C_D·A of the frame seen level (m²)
    frame_cd_top: float  # C_D·A of the frame seen from above (m²)
    payload_cd_area: float  # C_D·A of the payload (m², no torque on the frame)
    frame_drag_linear: float  # N per m/s of air speed, on every axis (PX4 SIH's SIH_KDV)
    motor_time_constant_s: float  # first-order lag of each rotor's thrust (0: instant)
    # Controllers (Table 1 and the PX4-like limits).
    kpp: float
    kpz: float
    kvz: float
    kpv: float
    kiv: float
    kdv: float
    kpa: float
    kia: float
    kda: float
    kpy: float
    kdy: float
    max_tilt_rad: float
    max_speed_mps: float
    max_climb_mps: float
    drag_feedforward: bool

    @classmethod
    def from_config(cls, cfg: Config, payload_mass_kg: float | None = None) -> MultirotorParams:
        a, p, c, s = cfg.airframe, cfg.payload, cfg.controller, cfg.sim
        mass = a.mass_kg + (p.carried_mass_kg if payload_mass_kg is None else payload_mass_kg)
        return cls(
            mass_kg=mass,
            rotor_count=a.rotor_count,
            geometry=a.geometry,
            ix=a.inertia_kgm2[0],
            iy=a.inertia_kgm2[1],
            iz=a.inertia_kgm2[2],
            arm_m=a.arm_length_m,
            k_b=a.thrust_coefficient,
            k_t=a.torque_coefficient,
            j_rotor=s.rotor_inertia_kgm2,
            omega_max=s.max_rotor_speed_rad_s,
            power_coefficient=a.power_coefficient,
            power_exponent=a.power_exponent,
            disc_area_m2=a.disc_area_m2,
            max_thrust_ratio=a.max_thrust_ratio,
            frame_cd_front=a.frame_drag.coefficient * a.frame_drag.frontal_area_m2,
            frame_cd_top=a.frame_drag.coefficient * a.frame_drag.top_area_m2,
            payload_cd_area=p.cd_area_m2,
            frame_drag_linear=a.frame_drag.linear_n_per_mps,
            motor_time_constant_s=a.motor_time_constant_s,
            kpp=c.position_kp,
            kpz=c.altitude_kp,
            kvz=c.vertical_velocity_kp,
            kpv=c.velocity_kp,
            kiv=c.velocity_ki,
            kdv=c.velocity_kd,
            kpa=c.attitude_kp,
            kia=c.attitude_ki,
            kda=c.attitude_kd,
            kpy=c.yaw_kp,
            kdy=c.yaw_kd,
            max_tilt_rad=math.radians(c.max_tilt_deg),
            max_speed_mps=c.max_speed_mps,
            max_climb_mps=c.max_climb_mps,
            drag_feedforward=c.drag_feedforward,
        )

    @property
    def rotors(self) -> tuple[Rotor, ...]:
        return rotor_layout(self.geometry, self.rotor_count, self.arm_m)

    @property
    def max_total_thrust_n(self) -> float:
        """Thrust with every rotor at ω_max (N): what a controller may ask for at most."""
        return self.rotor_count * self.k_b * self.omega_max * self.omega_max


class Environment6Dof:
    """Air density and wind at the vehicle's height, refreshed as it climbs."""

    def __init__(self, cfg: Config, headwind_override_mps: float | None = None) -> None:
        env = cfg.environment
        self._ground = env.ground_elevation_m
        self._alt0 = env.altitude_m
        self._v_ref = env.wind_speed_mps if headwind_override_mps is None else abs(headwind_override_mps)
        self._z_ref = env.wind_height_m
        self._alpha = env.hellman_exponent
        from_deg = (
            env.wind_from_deg
            if headwind_override_mps is None or headwind_override_mps >= 0
            else env.wind_from_deg + 180
        )
        # Air moves *towards* from+180°; in x-north/y-west: (cos, -sin) of the heading.
        to = math.radians(from_deg + 180.0)
        self._dir = (math.cos(to), -math.sin(to))

    def at(self, z_up_m: float) -> tuple[float, float, float]:
        """(ρ, wind x, wind y) at a height z above the take-off point (which is at altitude_m)."""
        altitude = self._alt0 + z_up_m
        rho = float(air_density(altitude))
        speed = float(wind_speed_at(altitude - self._ground, self._v_ref, self._z_ref, self._alpha))
        return rho, speed * self._dir[0], speed * self._dir[1]


class Multirotor:
    """State, dynamics and cascaded control of one multirotor."""

    def __init__(
        self, params: MultirotorParams, env: Environment6Dof, dt_s: float, attitude_dt_s: float | None = None
    ) -> None:
        self.p = params
        self.env = env
        self.dt = dt_s
        self._att_dt = dt_s if attitude_dt_s is None else attitude_dt_s
        # x, y, z, vx, vy, vz, φ, θ, ψ, φ̇, θ̇, ψ̇  (x north, y west, z up)
        self.s = [0.0] * 12
        rotors = params.rotors
        self.rotor_count = len(rotors)
        self._sums = rotor_sums(rotors, params.k_b, params.k_t)
        self._minv = mixer_inverse(rotors, params.k_b, params.k_t).tolist()
        self._w2_max = params.omega_max * params.omega_max
        tau = params.motor_time_constant_s
        # Exact first-order response over one step of a held command (1: no lag).
        self._lag = 1.0 - math.exp(-dt_s / tau) if tau > 0.0 else 1.0
        self._constants: tuple[float, ...] | None = None
        self.omega2 = [params.mass_kg * G0 / (self.rotor_count * params.k_b)] * self.rotor_count  # hover
        self.rho, self.wx, self.wy = env.at(0.0)
        self._refresh_air_every = max(1, round(0.1 / dt_s))
        self._steps = 0
        # Controller state.
        self.att_sp = (0.0, 0.0, 0.0)  # φ, θ, ψ set-points (rad)
        self.thrust_sp = params.mass_kg * G0
        self._int_vx = self._int_vy = 0.0
        self._int_att = [0.0, 0.0]
        self._prev_v = (0.0, 0.0)

    # ------------------------------------------------------------------ rotors

    @property
    def omega2(self) -> list[float]:
        """ω² of each rotor (rad²/s²) as they turn now, in the layout's order."""
        return list(self._w2)

    @omega2.setter
    def omega2(self, values: list[float]) -> None:
        """Set the rotor speeds at once, command and actual alike (a motor cut has no lag)."""
        if len(values) != self.rotor_count:
            raise InvalidArgument(f"{len(values)} rotor speeds for a {self.rotor_count}-rotor airframe")
        self._w2 = [float(v) for v in values]
        self._w2_cmd = list(self._w2)
        self._constants = None

    def set_params(self, params: MultirotorParams) -> None:
        """Other mass or drag mid-flight (a payload dropped); the rotor layout stays."""
        self.p = params
        self._constants = None

    def cap_thrust(self, fraction: float) -> None:
        """A fault (a sagging pack, a hot ESC): each rotor gives at most ``fraction`` of its full
        thrust from now on (ω² capped); 1 is the healthy airframe."""
        self._w2_max = max(0.0, min(1.0, fraction)) * self.p.omega_max * self.p.omega_max

    def apply_wrench(self, thrust_n: float, roll_nm: float, pitch_nm: float, yaw_nm: float) -> None:
        """Command the rotor speeds that produce this total thrust and these body torques.

        Body axes of Eqs. 11-13: roll about x (forward, north at zero yaw), pitch about y
        (left, west), yaw about z (up); so φ̈ = roll_nm / I_x plus Eq. 11's coupling terms.
        The minimum-norm ω² of the layout's allocation matrix, each clipped to [0, ω_max²]
        (past saturation the wrench is not met: PX4's "pseudo-inverse with output clipping").
        With a motor time constant the rotors follow the command with that lag.
        """
        hi = self._w2_max
        cmd = [
            min(hi, max(0.0, r0 * thrust_n + r1 * roll_nm + r2 * pitch_nm + r3 * yaw_nm))
            for r0, r1, r2, r3 in self._minv
        ]
        self._w2_cmd = cmd
        if self._lag >= 1.0:
            self._w2 = cmd  # shared: neither list is ever changed in place
        self._constants = None

    def rotor_wrench(self) -> tuple[float, float, float, float]:
        """(T, τ_x, τ_y, τ_z) of the rotors as they turn now (N, N·m), the inverse of the mixer."""
        thrust, tx, ty, tz, _ = self._sums(self._w2)
        return thrust, tx, ty, tz

    # ------------------------------------------------------------------ dynamics

    def _step_constants(self) -> tuple[float, ...]:
        """Everything Eqs. 8-13 need that is constant over one step (rotor speeds held)."""
        p = self.p
        thrust, tx, ty, tz, u4 = self._sums(self._w2)  # T, l·u₁, l·u₂, u₃, u₄ of Section 2.2
        k = 0.5 * self.rho / p.mass_kg
        return (
            thrust / p.mass_kg,
            self.wx,
            self.wy,
            k * p.frame_cd_front,
            k * p.frame_cd_top,
            k * p.payload_cd_area,
            p.frame_drag_linear / p.mass_kg,
            (p.iy - p.iz) / p.ix,
            tx / p.ix,
            p.j_rotor * u4 / p.ix,
            (p.iz - p.ix) / p.iy,
            ty / p.iy,
            p.j_rotor * u4 / p.iy,
            (p.ix - p.iy) / p.iz,
            tz / p.iz,
        )

    @staticmethod
    def _deriv(
        vx: float,
        vy: float,
        vz: float,
        phi: float,
        th: float,
        psi: float,
        phd: float,
        thd: float,
        psd: float,
        c: tuple[float, ...],
    ) -> tuple[float, float, float, float, float, float]:
        """Eqs. 8-13: (ẍ, ÿ, z̈, φ̈, θ̈, ψ̈). Positions do not enter, so they are not passed.

        The gyroscopic terms keep the paper's signs (−j θ̇ u₄ in Eq. 11 and −j φ̇ u₄ in Eq. 12).
        """
        tm, wx, wy, kf, kt, kp, kl, rx_, ux, jx, ry_, uy, jy, rz_, uz = c
        cphi, sphi = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(th), math.sin(th)
        cpsi, spsi = math.cos(psi), math.sin(psi)
        # Drag on the relative air velocity (Eqs. 8-10, 27); frame area follows the attitude.
        # k· = ½ρ C_D A / m of frame (front, top) and payload; kl a linear term on every axis
        # (PX4 SIH's airframe drag, 0 for the F550).
        rx, ry = vx - wx, vy - wy
        dx = kf * abs(cth) + kt * abs(sth) + kp
        dy = kf * abs(cphi) + kt * abs(sphi) + kp
        dz = kt * abs(cth * cphi) + kp
        ax = (sphi * spsi + cphi * cpsi * sth) * tm - (dx * abs(rx) + kl) * rx
        ay = (cphi * sth * spsi - cpsi * sphi) * tm - (dy * abs(ry) + kl) * ry
        az = cth * cphi * tm - (dz * abs(vz) + kl) * vz - G0
        return ax, ay, az, rx_ * thd * psd + ux - jx * thd, ry_ * phd * psd + uy - jy * phd, rz_ * phd * thd + uz

    def step(self) -> None:
        """Advance one classic RK4 step with the rotor speeds held over it (unrolled: hot loop)."""
        if self._steps % self._refresh_air_every == 0:
            self.rho, self.wx, self.wy = self.env.at(self.s[2])
            self._constants = None
        self._steps += 1
        h = self.dt
        hh = 0.5 * h
        c = self._constants
        if c is None:  # rotor speeds or air changed since the last step
            c = self._constants = self._step_constants()
        f = self._deriv
        x, y, z, vx, vy, vz, ph, th, ps, p, q, r = self.s
        # k1 at the start
        ax1, ay1, az1, pd1, qd1, rd1 = f(vx, vy, vz, ph, th, ps, p, q, r, c)
        # k2 at the midpoint along k1
        vx2, vy2, vz2 = vx + hh * ax1, vy + hh * ay1, vz + hh * az1
        p2, q2, r2 = p + hh * pd1, q + hh * qd1, r + hh * rd1
        ax2, ay2, az2, pd2, qd2, rd2 = f(vx2, vy2, vz2, ph + hh * p, th + hh * q, ps + hh * r, p2, q2, r2, c)
        # k3 at the midpoint along k2
        vx3, vy3, vz3 = vx + hh * ax2, vy + hh * ay2, vz + hh * az2
        p3, q3, r3 = p + hh * pd2, q + hh * qd2, r + hh * rd2
        ax3, ay3, az3, pd3, qd3, rd3 = f(vx3, vy3, vz3, ph + hh * p2, th + hh * q2, ps + hh * r2, p3, q3, r3, c)
        # k4 at the end along k3
        vx4, vy4, vz4 = vx + h * ax3, vy + h * ay3, vz + h * az3
        p4, q4, r4 = p + h * pd3, q + h * qd3, r + h * rd3
        ax4, ay4, az4, pd4, qd4, rd4 = f(vx4, vy4, vz4, ph + h * p3, th + h * q3, ps + h * r3, p4, q4, r4, c)
        h6 = h / 6.0
        self.s = [
            x + h6 * (vx + 2.0 * (vx2 + vx3) + vx4),
            y + h6 * (vy + 2.0 * (vy2 + vy3) + vy4),
            z + h6 * (vz + 2.0 * (vz2 + vz3) + vz4),
            vx + h6 * (ax1 + 2.0 * (ax2 + ax3) + ax4),
            vy + h6 * (ay1 + 2.0 * (ay2 + ay3) + ay4),
            vz + h6 * (az1 + 2.0 * (az2 + az3) + az4),
            ph + h6 * (p + 2.0 * (p2 + p3) + p4),
            th + h6 * (q + 2.0 * (q2 + q3) + q4),
            ps + h6 * (r + 2.0 * (r2 + r3) + r4),
            p + h6 * (pd1 + 2.0 * (pd2 + pd3) + pd4),
            q + h6 * (qd1 + 2.0 * (qd2 + qd3) + qd4),
            r + h6 * (rd1 + 2.0 * (rd2 + rd3) + rd4),
        ]
        if self._lag < 1.0:  # the rotors close a fraction of the gap to their command
            a = self._lag
            self._w2 = [w + a * (wc - w) for w, wc in zip(self._w2, self._w2_cmd, strict=True)]
            self._constants = None

    # ------------------------------------------------------------------ control

    def velocity_control(self, v_sp_ned: tuple[float, float, float], dt_s: float, yaw_sp: float = 0.0) -> None:
        """Velocity PID → tilt set-points, climb loop → thrust (Section 3.1.2), PX4-like limits."""
        p = self.p
        _, _, _, vx, vy, vz, phi, th, psi = self.s[:9]
        n_sp, e_sp, d_sp = v_sp_ned
        sx, sy = n_sp, -e_sp  # to x-north / y-west
        speed = math.hypot(sx, sy)
        if speed > p.max_speed_mps:
            sx, sy = sx * p.max_speed_mps / speed, sy * p.max_speed_mps / speed
        # Errors in the yaw frame (body x forward, y left).
        c, s_ = math.cos(psi), math.sin(psi)
        ex_w, ey_w = sx - vx, sy - vy
        ex, ey = c * ex_w + s_ * ey_w, -s_ * ex_w + c * ey_w
        ax_meas = (vx - self._prev_v[0]) / dt_s
        ay_meas = (vy - self._prev_v[1]) / dt_s
        self._prev_v = (vx, vy)
        ax_b, ay_b = c * ax_meas + s_ * ay_meas, -s_ * ax_meas + c * ay_meas
        self._int_vx += ex * dt_s
        self._int_vy += ey * dt_s
        th_ff = ph_ff = 0.0
        if p.drag_feedforward:
            # The tilt that holds the set-point speed against drag (Algorithm 1 at a = 0,
            # frame area at the current pitch), so the PID only handles the transients.
            rx, ry = sx - self.wx, sy - self.wy
            k = 0.5 * self.rho / p.mass_kg
            cdx = p.frame_cd_front * abs(math.cos(th)) + p.frame_cd_top * abs(math.sin(th)) + p.payload_cd_area
            cdy = p.frame_cd_front * abs(math.cos(phi)) + p.frame_cd_top * abs(math.sin(phi)) + p.payload_cd_area
            kl = p.frame_drag_linear / p.mass_kg
            dx, dy = k * cdx * rx * abs(rx) + kl * rx, k * cdy * ry * abs(ry) + kl * ry
            th_ff = math.atan((c * dx + s_ * dy) / G0)
            ph_ff = -math.atan((-s_ * dx + c * dy) / G0)
        th_sp = th_ff + p.kpv * ex + p.kiv * self._int_vx - p.kdv * ax_b
        ph_sp = ph_ff - (p.kpv * ey + p.kiv * self._int_vy - p.kdv * ay_b)
        tilt = math.hypot(th_sp, ph_sp)
        if tilt > p.max_tilt_rad:
            scale = p.max_tilt_rad / tilt
            th_sp, ph_sp = th_sp * scale, ph_sp * scale
            # Anti-windup: do not integrate while saturated.
            self._int_vx -= ex * dt_s
            self._int_vy -= ey * dt_s
        self.att_sp = (ph_sp, th_sp, yaw_sp)
        climb = max(-p.max_climb_mps, min(p.max_climb_mps, -d_sp))
        az = p.kvz * (climb - vz)
        tilt_cos = max(0.3, math.cos(phi) * math.cos(th))
        self.thrust_sp = p.mass_kg * (G0 + az) / tilt_cos

    def position_velocity(self, pos_sp_ned: tuple[float, float, float]) -> tuple[float, float, float]:
        """Position P loop (K_pp, altitude K_pz): the velocity set-point (NED) that holds a point."""
        p = self.p
        n, e, d = self.ned_position()
        return (p.kpp * (pos_sp_ned[0] - n), p.kpp * (pos_sp_ned[1] - e), p.kpz * (pos_sp_ned[2] - d))

    def attitude_control(self) -> None:
        """Attitude PD (Table 1) → (u₁, u₂, u₃) → :meth:`apply_wrench`.

        u₁, u₂ are newtons of differential thrust on the arm (Eqs. 11-12's l·u), u₃ newton-metres.
        """
        p = self.p
        phi, th, psi, phd, thd, psd = self.s[6:12]
        ph_sp, th_sp, psi_sp = self.att_sp
        e_ph, e_th = ph_sp - phi, th_sp - th
        if p.kia:
            self._int_att[0] += e_ph * self._att_dt
            self._int_att[1] += e_th * self._att_dt
        u1 = p.kpa * e_ph + p.kia * self._int_att[0] - p.kda * phd
        u2 = p.kpa * e_th + p.kia * self._int_att[1] - p.kda * thd
        e_psi = (psi_sp - psi + math.pi) % (2 * math.pi) - math.pi
        u3 = p.kpy * e_psi - p.kdy * psd
        self.apply_wrench(self.thrust_sp, p.arm_m * u1, p.arm_m * u2, u3)

    # ------------------------------------------------------------------ outputs

    def ned_position(self) -> tuple[float, float, float]:
        return (self.s[0], -self.s[1], -self.s[2])

    def ned_velocity(self) -> tuple[float, float, float]:
        return (self.s[3], -self.s[4], -self.s[5])

    def airspeed_and_inflow(self) -> tuple[float, float, float]:
        """(|V_rel|, edgewise X, through-disc Z) of the relative wind on the rotor disc."""
        _, _, _, vx, vy, vz, phi, th, psi = self.s[:9]
        rx, ry, rz = vx - self.wx, vy - self.wy, vz
        cphi, sphi, cth, sth, cpsi, spsi = (
            math.cos(phi),
            math.sin(phi),
            math.cos(th),
            math.sin(th),
            math.cos(psi),
            math.sin(psi),
        )
        nx = sphi * spsi + cphi * cpsi * sth  # thrust axis (Eqs. 8-10)
        ny = cphi * sth * spsi - cpsi * sphi
        nz = cth * cphi
        z = rx * nx + ry * ny + rz * nz
        v2 = rx * rx + ry * ry + rz * rz
        return math.sqrt(v2), math.sqrt(max(0.0, v2 - z * z)), z

    def drag_force_n(self) -> float:
        """Magnitude of the horizontal drag on frame and payload (N), for the Figure 8 panel."""
        p = self.p
        vx, vy = self.s[3], self.s[4]
        th = self.s[7]
        rx, ry = vx - self.wx, vy - self.wy
        cdx = p.frame_cd_front * abs(math.cos(th)) + p.frame_cd_top * abs(math.sin(th)) + p.payload_cd_area
        return 0.5 * self.rho * cdx * (rx * rx + ry * ry) + p.frame_drag_linear * math.hypot(rx, ry)

    def electrical_power_w(self) -> float:
        """Eq. 20 on every rotor, corrected by the thrust ratio of Eqs. 28-30 (Figure 7)."""
        p = self.p
        total = 0.0
        w2s = self._w2
        for w2 in w2s:
            total += w2 ** (0.5 * p.power_exponent)
        total *= p.power_coefficient
        mean_thrust = p.k_b * sum(w2s) / self.rotor_count
        if mean_thrust <= 0.0:
            return total
        _, x, z = self.airspeed_and_inflow()
        vh = math.sqrt(mean_thrust / (2.0 * self.rho * p.disc_area_m2))
        ratio = thrust_ratio_scalar(vh, x, z, p.max_thrust_ratio)
        return float(total * ratio ** (-0.5 * p.power_exponent))


def thrust_ratio_scalar(vh: float, x: float, z: float, max_ratio: float) -> float:
    """Eq. 29 for one disc: edgewise flow x, through-flow z (both m/s), hover inflow v_h."""
    if vh <= 0.0:
        return 1.0
    x2, vh4 = x * x, vh**4
    w0 = vh + z
    v = max(vh * vh / math.sqrt(x2 + w0 * w0 + 1e-300), -z + 1e-3 * vh)
    for _ in range(60):
        w = v + z
        s = x2 + w * w
        step = (v * v * s - vh4) / (2.0 * v * (s + v * w) + 1e-300)
        v -= step
        if abs(step) <= 1e-10 * vh:
            break
    inflow = v + z
    if inflow <= vh / max_ratio:
        return max_ratio
    return vh / inflow
