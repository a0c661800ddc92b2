"""Wind at flight altitude from a near-ground measurement: the power law of Eq. 26."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtdpd.errors import PhysicsError
from rtdpd.hellman import HELLMAN_EXPONENTS as HELLMAN_EXPONENTS  # the table of Table 2, kept numpy-free


def hellman_exponent(terrain: str | float) -> float:
    """The Hellman exponent α of Table 2, by name (``"neutral-coast"``) or as a number."""
    if isinstance(terrain, str):
        try:
            return HELLMAN_EXPONENTS[terrain]
        except KeyError as exc:
            raise PhysicsError(
                f"unknown Hellman terrain {terrain!r}; use one of {', '.join(HELLMAN_EXPONENTS)} or a number"
            ) from exc
    alpha = float(terrain)
    if not (0.0 <= alpha <= 1.0):
        raise PhysicsError(f"Hellman exponent must be within [0, 1], got {alpha}")
    return alpha


def wind_speed_at(
    height_m: ArrayLike, ground_speed_mps: float, ground_height_m: float, alpha: float
) -> NDArray[np.float64] | float:
    """Eq. 26: V_w = v_g (z / z_g)^α, with heights above ground level (m).

    Heights at or below 0 m give 0 (the law goes to zero at the ground).
    """
    if ground_height_m <= 0.0 or not math.isfinite(ground_height_m):
        raise PhysicsError(f"wind reference height must be > 0 m, got {ground_height_m}")
    z = np.maximum(np.asarray(height_m, dtype=float), 0.0)
    v = ground_speed_mps * (z / ground_height_m) ** alpha
    return float(v) if v.ndim == 0 else v


def headwind_component(wind_speed_mps: float, wind_from_deg: float, track_deg: float) -> float:
    """Along-track head wind (m/s, positive against the direction of travel).

    ``wind_from_deg`` is the meteorological direction the wind blows *from*; ``track_deg``
    the course flown, both clockwise from north.
    """
    return wind_speed_mps * math.cos(math.radians(wind_from_deg - track_deg))
