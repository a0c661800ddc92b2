"""Rotor thrust, rotor speed and electrical power (Eq. 20), with the forward-flight thrust
deficit of Eqs. 28-30 (Section 3.5).

Sign convention (the paper's Eq. 29-30 need one; this is the one for which Figure 6's
description holds): the pitch β is the forward tilt of the rotor disc (nose down positive)
and the airspeed V is positive when the air comes at the nose. The free stream then adds
``V sin β`` to the flow through the disc, as a climb would:

    v_i = v_h² / sqrt((V cos β)² + (v_i + V sin β)²)          (Eq. 30, v_α for the paper's v_β)
    T/T_h = v_h / (v_i + V sin β)                               (Eq. 29)

so T/T_h > 1 at low pitch (translational lift) and < 1 at high pitch and speed.

Power (Figure 7): a rotor that must deliver thrust T in forward flight spins as fast as a
hovering rotor delivering T / (T/T_h); Eq. 20 then gives its electrical power.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtdpd.errors import PhysicsError

_NEWTON_TOL = 1e-10
_NEWTON_MAX_ITER = 60


def rotor_speed(thrust_per_rotor_n: ArrayLike, thrust_coefficient: float) -> NDArray[np.float64]:
    """ω (rad/s) from T_N = k_b ω² (the hover thrust model)."""
    t = np.asarray(thrust_per_rotor_n, dtype=np.float64)
    if np.any(t < 0):
        raise PhysicsError("rotor thrust must be >= 0 N")
    return np.sqrt(t / thrust_coefficient)


def rotor_power(omega_rad_s: ArrayLike, power_coefficient: float, power_exponent: float) -> NDArray[np.float64]:
    """Eq. 20: electrical power of one rotor (W), P_N = c ω^e."""
    return power_coefficient * np.asarray(omega_rad_s, dtype=np.float64) ** power_exponent


def hover_induced_velocity(
    thrust_per_rotor_n: ArrayLike, rho_kgm3: ArrayLike, disc_area_m2: float
) -> NDArray[np.float64]:
    """Eq. 28: v_h = sqrt(T_h / (2 ρ A)) (m/s)."""
    thrust = np.asarray(thrust_per_rotor_n, dtype=np.float64)
    return np.sqrt(thrust / (2.0 * np.asarray(rho_kgm3, dtype=np.float64) * disc_area_m2))


def induced_velocity(v_hover_mps: ArrayLike, airspeed_mps: ArrayLike, pitch_rad: ArrayLike) -> NDArray[np.float64]:
    """Eq. 30 solved for v_i (m/s) by Newton's method on v²((V cos β)² + (v + V sin β)²) = v_h⁴.

    The start is Glauert's high-speed estimate, kept right of ``−V sin β`` so Newton lands
    on the normal working state (never on a vortex-ring branch of the quartic).
    """
    vh = np.asarray(v_hover_mps, dtype=np.float64)
    v_air = np.asarray(airspeed_mps, dtype=np.float64)
    beta = np.asarray(pitch_rad, dtype=np.float64)
    x2 = (v_air * np.cos(beta)) ** 2
    z = v_air * np.sin(beta)
    vh2 = vh * vh
    vh4 = vh2 * vh2
    # Glauert: v_i ≈ v_h² / |V_total| with the hover inflow as first guess for v_i.
    w0 = vh + z
    v: NDArray[np.float64] = np.maximum(vh2 / np.sqrt(x2 + w0 * w0 + 1e-300), -z + 1e-3 * vh)
    tol = _NEWTON_TOL * (vh.max(initial=0.0) + 1e-12)
    for i in range(_NEWTON_MAX_ITER):
        w = v + z
        s = x2 + w * w
        step = (v * v * s - vh4) / (2.0 * v * (s + v * w) + 1e-300)
        v = v - step
        if i >= 2 and np.abs(step).max(initial=0.0) <= tol:
            return v
    raise PhysicsError("induced velocity (Eq. 30) did not converge")


def thrust_ratio(
    airspeed_mps: ArrayLike,
    pitch_rad: ArrayLike,
    thrust_per_rotor_n: ArrayLike,
    rho_kgm3: ArrayLike,
    disc_area_m2: float,
    max_ratio: float = np.inf,
) -> NDArray[np.float64]:
    """Eq. 29: T/T_h at forward airspeed V and disc tilt β (dimensionless), capped at ``max_ratio``.

    The cap guards the corner where momentum theory breaks down (free stream blowing *up*
    through a nose-up disc, inflow → 0), which would otherwise promise free flight.
    """
    vh = hover_induced_velocity(thrust_per_rotor_n, rho_kgm3, disc_area_m2)
    vi = induced_velocity(vh, airspeed_mps, pitch_rad)
    inflow = vi + np.asarray(airspeed_mps, dtype=np.float64) * np.sin(np.asarray(pitch_rad, dtype=np.float64))
    floor = vh / max_ratio
    return np.where(inflow > floor, vh / np.maximum(inflow, 1e-300), max_ratio)


def electrical_power(
    thrust_n: ArrayLike,
    airspeed_mps: ArrayLike,
    pitch_rad: ArrayLike,
    rho_kgm3: ArrayLike,
    *,
    rotor_count: int,
    thrust_coefficient: float,
    power_coefficient: float,
    power_exponent: float,
    disc_area_m2: float,
    max_thrust_ratio: float,
    thrust_deficit: bool = True,
) -> NDArray[np.float64]:
    """Total electrical power (W) for a total thrust, shared equally by the rotors.

    With ``thrust_deficit=False`` this is plain Eq. 20 on T = k_b ω²; the paper shows (and
    we confirm) that without the correction λ barely changes the profile.
    """
    per_rotor = np.asarray(thrust_n, dtype=np.float64) / rotor_count
    if thrust_deficit:
        ratio = thrust_ratio(airspeed_mps, pitch_rad, per_rotor, rho_kgm3, disc_area_m2, max_thrust_ratio)
        per_rotor = per_rotor / ratio
    # ω^e = (T/k_b)^(e/2): one power instead of a sqrt and a power.
    return rotor_count * power_coefficient * (per_rotor / thrust_coefficient) ** (0.5 * power_exponent)
