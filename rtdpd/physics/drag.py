"""Aerodynamic drag of the airframe and of the carried payload (Eq. 27).

Forces are signed along the relative air velocity: a positive airspeed (air coming at the
nose) gives a positive drag, which *opposes* the motion. Besides the paper's quadratic
bluff-body drag an optional linear term ``k V`` is there because PX4's SIH simulator models
its whole airframe that way (SIH_KDV): an airframe taken from it keeps its drag.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def drag_force(
    airspeed_mps: ArrayLike, rho_kgm3: ArrayLike, cd_area_m2: ArrayLike, linear_n_per_mps: float = 0.0
) -> NDArray[np.float64]:
    """F = ½ ρ C_D A v|v| + k v (N); keeps the sign of the airspeed."""
    v = np.asarray(airspeed_mps, dtype=np.float64)
    quadratic = 0.5 * np.asarray(rho_kgm3, dtype=np.float64) * np.asarray(cd_area_m2, dtype=np.float64) * v * np.abs(v)
    return quadratic + linear_n_per_mps * v if linear_n_per_mps else quadratic


def frame_cd_area(
    pitch_rad: ArrayLike, drag_coefficient: float, frontal_area_m2: float, top_area_m2: float
) -> NDArray[np.float64]:
    """C_D·A of the bare frame at a pitch angle (m^2).

    Pitching forward turns the top of the frame into the wind, which is why the drag of
    Eq. 8 depends on θ and Algorithm 1 needs a fixed point at all.
    """
    theta = np.asarray(pitch_rad, dtype=np.float64)
    return drag_coefficient * (frontal_area_m2 * np.abs(np.cos(theta)) + top_area_m2 * np.abs(np.sin(theta)))
