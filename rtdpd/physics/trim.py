"""Algorithm 1: the pitch that holds altitude while accelerating against drag, and the
electrical power that flight condition costs.

The reduced model of Eq. 14 with ``z̈ = 0`` and ``φ = 0``: ``m a = m g tan θ − D(V_air, θ)``,
``T = m g / cos θ``. The frame's drag depends on θ, so θ is a fixed point; the paper's
loop condition is inverted (it must iterate *while* the change exceeds the tolerance).
``D`` is the quadratic drag of frame and payload plus an optional linear ``k V``
(``airframe.frame_drag.linear_n_per_mps``), which does not depend on θ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtdpd.errors import PhysicsError
from rtdpd.physics.atmosphere import G0
from rtdpd.physics.drag import drag_force, frame_cd_area
from rtdpd.physics.propulsion import electrical_power

PITCH_TOL_RAD = 1e-9
PITCH_MAX_ITER = 100


@dataclass(frozen=True)
class ReducedModel:
    """Parameters of the translational model (Sections 2.2, 3.4, 3.5), SI units throughout.

    Hashable, so it can key the planner's table cache.
    """

    mass_kg: float
    rotor_count: int
    thrust_coefficient: float
    power_coefficient: float
    power_exponent: float
    disc_area_m2: float
    max_thrust_ratio: float
    frame_drag_coefficient: float
    frame_frontal_area_m2: float
    frame_top_area_m2: float
    payload_cd_area_m2: float
    frame_linear_drag_n_per_mps: float = 0.0
    thrust_deficit: bool = True
    gravity_mps2: float = G0

    def cd_area(self, pitch_rad: ArrayLike) -> NDArray[np.float64]:
        """Total C_D·A (m^2): frame (pitch dependent) plus payload (hangs level, Section 3.6)."""
        return (
            frame_cd_area(pitch_rad, self.frame_drag_coefficient, self.frame_frontal_area_m2, self.frame_top_area_m2)
            + self.payload_cd_area_m2
        )

    def pitch_fixed_point(
        self, accel_mps2: ArrayLike, airspeed_mps: ArrayLike, rho_kgm3: ArrayLike, tol_rad: float = PITCH_TOL_RAD
    ) -> NDArray[np.float64]:
        """Algorithm 1 as printed (loop condition corrected): θ ← atan((a + D(V, θ)/m) / g),
        iterated while any element moved more than ``tol_rad``. Broadcasts over its inputs.

        Kept as the reference; :meth:`pitch` finds the same root in fewer steps.
        """
        a, h = self._drag_accel_terms(accel_mps2, airspeed_mps, rho_kgm3)
        g = self.gravity_mps2
        kf, kt, kp = self._drag_areas()
        theta = np.arctan((a + h * (kf + kp)) / g)
        for _ in range(PITCH_MAX_ITER):
            cd_a = kf * np.abs(np.cos(theta)) + kt * np.abs(np.sin(theta)) + kp
            new = np.arctan((a + h * cd_a) / g)
            if np.abs(new - theta).max(initial=0.0) <= tol_rad:
                return new
            theta = new
        raise PhysicsError("Algorithm 1 (pitch fixed point) did not converge; check the drag areas")

    def pitch(self, accel_mps2: ArrayLike, airspeed_mps: ArrayLike, rho_kgm3: ArrayLike) -> NDArray[np.float64]:
        """θ (rad, nose down positive) of Algorithm 1's fixed point, by Newton's method on tan θ.

        With t = tan θ the fixed point is F(t) = g t − a − h (k_p + (k_f + k_t |t|) / √(1+t²)) = 0,
        h = ½ρV|V|/m, and ``a`` carries the linear drag's k V/m. F is increasing (its derivative
        is ≥ g − h k_t > 0 in the envelope), so the root is unique and equals the fixed point's;
        Newton needs 3–4 steps where the fixed point needs 10–15, which matters for the
        planner's replan row.
        """
        a, h = self._drag_accel_terms(accel_mps2, airspeed_mps, rho_kgm3)
        g = self.gravity_mps2
        kf, kt, kp = self._drag_areas()
        rhs0 = a + h * kp
        t = (rhs0 + h * kf) / g
        for i in range(PITCH_MAX_ITER):
            r2 = 1.0 / (1.0 + t * t)
            r = np.sqrt(r2)
            at = np.abs(t)
            q = kf + kt * at
            f = g * t - rhs0 - h * q * r
            df = g - h * r * (kt * np.sign(t) - q * t * r2)
            step = f / df
            t = t - step
            if i >= 2 and np.abs(step).max(initial=0.0) <= PITCH_TOL_RAD:
                return np.arctan(t)
        raise PhysicsError("pitch (Algorithm 1) did not converge; check the drag areas")

    def _drag_areas(self) -> tuple[float, float, float]:
        c = self.frame_drag_coefficient
        return c * self.frame_frontal_area_m2, c * self.frame_top_area_m2, self.payload_cd_area_m2

    def _drag_accel_terms(
        self, accel_mps2: ArrayLike, airspeed_mps: ArrayLike, rho_kgm3: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(a, h) with h = ½ρV|V|/m, so that the drag deceleration is h·C_D A (+ the linear
        drag's k V/m, which needs no fixed point and is folded into ``a``)."""
        a = np.asarray(accel_mps2, dtype=np.float64)
        v = np.asarray(airspeed_mps, dtype=np.float64)
        if self.frame_linear_drag_n_per_mps:
            a = a + self.frame_linear_drag_n_per_mps * v / self.mass_kg
        return a, 0.5 * np.asarray(rho_kgm3, dtype=np.float64) * v * np.abs(v) / self.mass_kg

    def drag(self, airspeed_mps: ArrayLike, pitch_rad: ArrayLike, rho_kgm3: ArrayLike) -> NDArray[np.float64]:
        """Total drag (N) opposing the airspeed."""
        return drag_force(airspeed_mps, rho_kgm3, self.cd_area(pitch_rad), self.frame_linear_drag_n_per_mps)

    def thrust(self, pitch_rad: ArrayLike) -> NDArray[np.float64]:
        """Total thrust (N) that holds altitude at a pitch: T = m g / cos θ."""
        return self.mass_kg * self.gravity_mps2 / np.cos(np.asarray(pitch_rad, dtype=np.float64))

    def power_at_pitch(self, pitch_rad: ArrayLike, airspeed_mps: ArrayLike, rho_kgm3: ArrayLike) -> NDArray[np.float64]:
        """Electrical power (W) at a known pitch (thrust deficit applied unless disabled)."""
        return electrical_power(
            self.thrust(pitch_rad),
            airspeed_mps,
            pitch_rad,
            rho_kgm3,
            rotor_count=self.rotor_count,
            thrust_coefficient=self.thrust_coefficient,
            power_coefficient=self.power_coefficient,
            power_exponent=self.power_exponent,
            disc_area_m2=self.disc_area_m2,
            max_thrust_ratio=self.max_thrust_ratio,
            thrust_deficit=self.thrust_deficit,
        )

    def power(
        self, accel_mps2: ArrayLike, airspeed_mps: ArrayLike, rho_kgm3: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Electrical power (W) and pitch (rad) for an acceleration at an airspeed."""
        theta = self.pitch(accel_mps2, airspeed_mps, rho_kgm3)
        return self.power_at_pitch(theta, airspeed_mps, rho_kgm3), theta

    def hover_power(self, rho_kgm3: float) -> float:
        """Electrical power (W) to hover in still air."""
        return float(self.power_at_pitch(0.0, 0.0, rho_kgm3))
