"""PX4's parameter values as a person reads them.

PX4 stores REAL32 parameters as float32: MAVSDK hands back the float32 widened to a double, so
1.8 arrives as 1.7999999523162842. :func:`px4_float` gives the shortest decimal that is the same
float32 (1.8), which is the value the user set and the one to show and log.
"""

from __future__ import annotations

import math
import struct


def _as_float32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def px4_float(value: float) -> float:
    """The shortest decimal that rounds to the same float32 as ``value`` (non-finite and values
    outside float32's range unchanged)."""
    x = float(value)
    if not math.isfinite(x):
        return x
    try:
        single = _as_float32(x)
    except OverflowError:
        return x
    for digits in range(1, 10):  # 9 significant digits always round-trip a float32
        shortest = float(f"{single:.{digits}g}")
        if _as_float32(shortest) == single:
            return shortest
    return single
