"""The acceleration a planned profile asks for, read so that the set-points change smoothly.

The planner's profile is a speed at each interval boundary on a Δv grid, with constant
acceleration within an interval (v² linear in distance). Its acceleration therefore steps at
every boundary: in cruise, where the optimum lies between two grid speeds, a 0.1 m/s step over
a 1 m interval at 11 m/s is 1.1 m/s² one interval and 0 or −1.1 m/s² the next. The PX4 lead
(:mod:`rtdpd.mission.response`) turns acceleration into set-point through
``(1 + K_d) / K_p`` (0.67 s with PX4's defaults), so read point by point those steps became
0.73 m/s jumps of the set-point, once per interval, and PX4 flies OFFBOARD set-points without
any smoothing of its own (its MPC_JERK_* and MPC_ACC_HOR act only in its own Auto and manual
modes). That was the 11.37 ↔ 10.62 m/s alternation of λ 0.2 with Table 1's payload.

The fix is at the reading, not in PX4: the acceleration is averaged over a window of
distance centred on the point read, which for a profile of constant acceleration changes
nothing (no lag: the braking onset comes as early as before) and turns each step into a ramp
over the window (jerk ≤ step / window time). With v² piecewise linear the average over
``[x0, x1]`` is exact and cheap: ``(v²(x1) − v²(x0)) / (2 (x1 − x0))``.

Pure: no state, no clock.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Profile = Sequence[float] | NDArray[np.float64]

#: Window of the average, in seconds of flight at the speed flown (s): 0.3 s keeps a 1.1 m/s²
#: grid step under 0.05 m/s of set-point change per 50 Hz tick at 11 m/s, and is short against
#: the 1 s PX4's velocity loop needs to follow, so a real change of acceleration is not blurred.
WINDOW_S = 0.3
#: Narrowest window (m), for slow flight where a fraction of a second is a few centimetres.
MIN_WINDOW_M = 0.5


def speed_squared(edges: Sequence[float], policy: Profile, x: float) -> float:
    """v² of the profile at ``x`` metres into it (clamped to its ends)."""
    last = len(edges) - 1
    if x <= edges[0]:
        return float(policy[0]) ** 2
    if x >= edges[last]:
        return float(policy[last]) ** 2
    i = min(bisect.bisect_right(edges, x) - 1, last - 1)
    v0, v1 = float(policy[i]), float(policy[i + 1])
    frac = (x - edges[i]) / (edges[i + 1] - edges[i])
    return v0 * v0 + (v1 * v1 - v0 * v0) * frac


def mean_acceleration(
    edges: Sequence[float], policy: Profile, x: float, speed_mps: float, x_max: float | None = None
) -> float:
    """The profile's acceleration averaged over a window centred on ``x`` (m/s²).

    The window is :data:`WINDOW_S` of flight at ``speed_mps`` (at least :data:`MIN_WINDOW_M`),
    kept within the profile and below ``x_max`` (the part of a horizon worth reading); where it
    is cut, the average is over what is left of it.
    """
    hi_end = edges[-1] if x_max is None else min(edges[-1], x_max)
    half = 0.5 * max(MIN_WINDOW_M, abs(speed_mps) * WINDOW_S)
    x0, x1 = max(edges[0], x - half), min(hi_end, x + half)
    if x1 - x0 < 1e-6:
        i = max(0, min(bisect.bisect_right(edges, x) - 1, len(edges) - 2))
        v0, v1 = float(policy[i]), float(policy[i + 1])
        return (v1 * v1 - v0 * v0) / (2.0 * (edges[i + 1] - edges[i]))
    return (speed_squared(edges, policy, x1) - speed_squared(edges, policy, x0)) / (2.0 * (x1 - x0))


#: Time constant of the reference's smoothing across replans (s). Each replan shifts the
#: profile by an interval, so the point read ahead jumps back by one interval at every
#: boundary (11 times a second at 11 m/s) and the acceleration read saw-tooths at that rate;
#: and a replan from the speed really flown starts a profile whose speed at the point read
#: differs from the last one's by up to a few tenths of a m/s in an acceleration. Both are
#: smoothed with this time constant: 0.2 s damps the 11 Hz saw-tooth by a factor ~14 and is
#: short against the ~1 s PX4's velocity loop takes to follow.
SMOOTH_TAU_S = 0.2


class ReferenceSmoother:
    """The (speed, acceleration) reference made continuous, on the samples' own times.

    The acceleration goes through a first-order low pass. A replan's jump of the speed is
    taken as an offset, added to the set-point, that decays with the same time constant, so
    the set-point is continuous and reaches the new profile within a few tenths of a second
    (the offset is not part of the reference the drag model is evaluated at).
    """

    def __init__(self, tau_s: float = SMOOTH_TAU_S) -> None:
        self.tau_s = tau_s
        self._t: float | None = None
        self._a = 0.0
        self._v = 0.0  # the last speed handed out
        self._offset = 0.0  # speed still owed to the last profile (m/s)

    def update(self, t_s: float, v_mps: float, a_mps2: float, replanned: bool) -> tuple[float, float]:
        """(speed offset, smoothed acceleration) at ``t_s`` for the raw reference; ``replanned``: the
        profile changed since the last call. A gap of more than a few time constants (an
        outage, a new leg) starts afresh at the raw values."""
        if self._t is None or not (0.0 < t_s - self._t <= 5.0 * self.tau_s):
            self.reset(t_s, v_mps, a_mps2)
            return 0.0, a_mps2
        dt = t_s - self._t
        k = dt / (self.tau_s + dt)
        if replanned:
            self._offset = self._v + self._a * dt - v_mps
        else:
            self._offset -= k * self._offset
        self._a += k * (a_mps2 - self._a)
        self._t, self._v = t_s, v_mps + self._offset
        return self._offset, self._a

    def reset(self, t_s: float, v_mps: float, a_mps2: float) -> None:
        """Follow the raw values (where the reference must not lag, e.g. holding B)."""
        self._t, self._v, self._a, self._offset = t_s, v_mps, a_mps2, 0.0
