"""US Standard Atmosphere 1976 (Section 3.2): air density by altitude.

Valid from -610 m to 47 km geometric altitude (troposphere, tropopause and the two lower
stratosphere layers); a multi-rotor never leaves the first layer, the rest is there so a
typo in a config does not silently extrapolate a lapse rate into nonsense.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtdpd.errors import PhysicsError

G0 = 9.80665  # m/s^2, standard gravity
R_AIR = 287.05287  # J/(kg K), specific gas constant of dry air (R* / M0 of USSA 1976)
EARTH_RADIUS_M = 6_356_766.0  # radius used by USSA 1976 for geopotential altitude
SEA_LEVEL_TEMPERATURE_K = 288.15
SEA_LEVEL_PRESSURE_PA = 101_325.0
SEA_LEVEL_DENSITY = SEA_LEVEL_PRESSURE_PA / (R_AIR * SEA_LEVEL_TEMPERATURE_K)  # 1.2250 kg/m^3

# Layer bases in geopotential metres and their lapse rates (K/m).
_BASE_H = np.array([0.0, 11_000.0, 20_000.0, 32_000.0])
_LAPSE = np.array([-0.0065, 0.0, 0.001, 0.0028])
_TOP_GEOMETRIC_M = 47_000.0 * EARTH_RADIUS_M / (EARTH_RADIUS_M - 47_000.0)
_BOTTOM_GEOMETRIC_M = -610.0


def _layer_bases() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    temps = [SEA_LEVEL_TEMPERATURE_K]
    press = [SEA_LEVEL_PRESSURE_PA]
    for i in range(1, len(_BASE_H)):
        dh = _BASE_H[i] - _BASE_H[i - 1]
        t0, p0, lapse = temps[-1], press[-1], _LAPSE[i - 1]
        t1 = t0 + lapse * dh
        if lapse == 0.0:
            p1 = p0 * np.exp(-G0 * dh / (R_AIR * t0))
        else:
            p1 = p0 * (t1 / t0) ** (-G0 / (R_AIR * lapse))
        temps.append(t1)
        press.append(p1)
    return np.array(temps), np.array(press)


_BASE_T, _BASE_P = _layer_bases()


def geopotential_altitude(altitude_m: ArrayLike) -> NDArray[np.float64]:
    """Geometric altitude (m above mean sea level) to geopotential altitude (m')."""
    z = np.asarray(altitude_m, dtype=np.float64)
    return EARTH_RADIUS_M * z / (EARTH_RADIUS_M + z)


def isa_state(altitude_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Temperature (K), pressure (Pa) and density (kg/m^3) at a geometric altitude (m AMSL).

    Vectorised: any array shape in, the same shape out for each of the three.
    """
    z = np.asarray(altitude_m, dtype=np.float64)
    if not np.all(np.isfinite(z)) or np.any(z < _BOTTOM_GEOMETRIC_M) or np.any(z > _TOP_GEOMETRIC_M):
        raise PhysicsError(
            f"altitude outside the modelled atmosphere ({_BOTTOM_GEOMETRIC_M:.0f} m to 47 km): {altitude_m!r}"
        )
    h = geopotential_altitude(z)
    layer = np.clip(np.searchsorted(_BASE_H, h, side="right") - 1, 0, len(_BASE_H) - 1)
    t0, p0, lapse, hb = _BASE_T[layer], _BASE_P[layer], _LAPSE[layer], _BASE_H[layer]
    temperature = t0 + lapse * (h - hb)
    isothermal = lapse == 0.0
    safe_lapse = np.where(isothermal, 1.0, lapse)
    p_grad = p0 * (temperature / t0) ** (-G0 / (R_AIR * safe_lapse))
    p_iso = p0 * np.exp(-G0 * (h - hb) / (R_AIR * t0))
    pressure = np.where(isothermal, p_iso, p_grad)
    density = pressure / (R_AIR * temperature)
    return temperature, pressure, density


def air_density(altitude_m: ArrayLike) -> NDArray[np.float64] | float:
    """ISA air density (kg/m^3) at a geometric altitude (m AMSL); scalar in, float out."""
    rho = isa_state(altitude_m)[2]
    return float(rho) if rho.ndim == 0 else rho
