"""How an arrival at B went, from a flown track: the figures issue 9 holds a transport to.

Pure: fed times and positions (and B), returns the overshoot past B along the track and the
time from first coming within the tolerance of B to being settled there (within the
tolerance and slower than the arrival speed), the same definitions for the simulator, the
test vehicle and a real PX4's flight log.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Arrival:
    overshoot_m: float  # largest distance flown past B along A→B (0 if never past)
    first_within_s: float  # first time within the tolerance of B (NaN if never)
    settled_s: float  # first time within the tolerance and below the speed, staying within it (NaN if never)

    @property
    def settle_s(self) -> float:
        """Seconds from first within the tolerance to settled."""
        return self.settled_s - self.first_within_s


def arrival(
    t_s: Sequence[float],
    north_east_m: Sequence[tuple[float, float]],
    velocity_ne_mps: Sequence[tuple[float, float]],
    start_ne_m: tuple[float, float],
    goal_ne_m: tuple[float, float],
    *,
    tolerance_m: float = 0.3,
    speed_mps: float = 0.2,
) -> Arrival:
    """Arrival figures of one track (any consistent NE frame; samples in time order)."""
    dn, de = goal_ne_m[0] - start_ne_m[0], goal_ne_m[1] - start_ne_m[1]
    length = math.hypot(dn, de)
    ux, uy = (dn / length, de / length) if length > 0 else (1.0, 0.0)
    over = 0.0
    first = settled = math.nan
    for t, (n, e), (vn, ve) in zip(t_s, north_east_m, velocity_ne_mps, strict=True):
        past = (n - goal_ne_m[0]) * ux + (e - goal_ne_m[1]) * uy
        over = max(over, past)
        dist = math.hypot(n - goal_ne_m[0], e - goal_ne_m[1])
        if dist <= tolerance_m:
            if math.isnan(first):
                first = t
            if math.isnan(settled) and math.hypot(vn, ve) <= speed_mps:
                settled = t
        elif not math.isnan(settled):
            settled = math.nan  # left the tolerance again: not settled yet
    return Arrival(over, first, settled)


class SettledAtB:
    """How long the vehicle has stayed at B without a break: within ``tolerance_m`` of it and
    below ``speed_mps``, sample after sample (the hold at B's own evidence that PX4 can have the
    vehicle back, whatever a model of PX4's integrator still predicts). Pure; fed samples."""

    def __init__(self, tolerance_m: float, speed_mps: float) -> None:
        self.tolerance_m = tolerance_m
        self.speed_mps = speed_mps
        self._since: float | None = None
        self.held_s = 0.0

    def update(self, t_s: float, distance_m: float, speed_mps: float) -> float:
        """Seconds settled at B up to this sample (0 when it is not)."""
        if distance_m <= self.tolerance_m and speed_mps <= self.speed_mps and math.isfinite(distance_m):
            if self._since is None:
                self._since = t_s
            self.held_s = t_s - self._since
        else:
            self._since, self.held_s = None, 0.0
        return self.held_s


#: Gain (1/s²) and limit (m/s) of :class:`StopIntegral`.
STOP_KI = 0.3
#: Its cross-track gain (1/s²) during the transport, against the transport's K_pp of 0.4 1/s
#: (damping 0.9): the vehicle reaches the final horizon on the track, not 1 m beside it.
TRANSPORT_KI = 0.04
STOP_I_MAX_MPS = 0.8
#: Longest sample gap (s) integrated as one step.
STOP_MAX_DT_S = 0.2


class StopIntegral:
    """The integral part of the hold at B (m/s per axis: along the track towards B, and to the
    right of it). A velocity estimate that disagrees with the position (PX4 SIH: 0.3–0.6 m/s
    for seconds) leaves a proportional hold off B by bias / K_p: PX4 holds its *estimated*
    velocity at the set-point while the position walks. The integral of the position error
    takes the bias up, so the stop ends on B in both axes. Cross-track it runs through the
    whole leg (slowly in the transport: ``cross_ki``); along the track only once arrived
    (before that the along-track error is the approach itself). Clamped; no I/O, no clock."""

    def __init__(self, ki: float = STOP_KI, limit_mps: float = STOP_I_MAX_MPS) -> None:
        self.ki = ki
        self.limit_mps = limit_mps
        self.along_mps = 0.0
        self.cross_mps = 0.0
        self._t: float | None = None

    def update(
        self, t_s: float, along_err_m: float, cross_err_m: float, *, along: bool, cross_ki: float | None = None
    ) -> tuple[float, float]:
        """Errors (m) towards B along and to the right of the track; returns (along, cross) terms."""
        dt = 0.0 if self._t is None else t_s - self._t
        self._t = t_s
        if not (0.0 < dt <= STOP_MAX_DT_S) or not (math.isfinite(along_err_m) and math.isfinite(cross_err_m)):
            return self.along_mps, self.cross_mps
        lim = self.limit_mps
        ki = self.ki if cross_ki is None else cross_ki
        self.cross_mps = max(-lim, min(lim, self.cross_mps + ki * cross_err_m * dt))
        if along:
            self.along_mps = max(-lim, min(lim, self.along_mps + self.ki * along_err_m * dt))
        return self.along_mps, self.cross_mps


#: Window (s) and limit (m/s) of :class:`VelocityBias`.
BIAS_WINDOW_S = 2.0
BIAS_MAX_MPS = 0.8


class VelocityBias:
    """How far the reported velocity runs ahead of the reported position (m/s, north, east):
    the mean velocity over the last ``window_s`` minus the displacement over it. PX4 SIH's
    estimates disagree by 0.3–0.6 m/s, wandering over ~10 s; PX4 holds its *estimated*
    velocity at the set-point, so a hold on B that trusts it sits bias / K_p beside B. The stop
    flies the position's velocity (the reported one less this) and adds it to the set-point.
    Exact for any motion sampled evenly (mean velocity = displacement / time). Pure."""

    def __init__(self, window_s: float = BIAS_WINDOW_S, limit_mps: float = BIAS_MAX_MPS) -> None:
        self.window_s = window_s
        self.limit_mps = limit_mps
        self._rows: deque[tuple[float, float, float, float, float]] = deque()
        self.bias_ne = (0.0, 0.0)

    def update(
        self, t_s: float, north_east_m: tuple[float, float], velocity_ne: tuple[float, float]
    ) -> tuple[float, float]:
        rows = self._rows
        if rows and not (0.0 < t_s - rows[-1][0] <= STOP_MAX_DT_S):
            rows.clear()  # a gap (or time running back): start the window afresh
        rows.append((t_s, north_east_m[0], north_east_m[1], velocity_ne[0], velocity_ne[1]))
        while rows[-1][0] - rows[0][0] > self.window_s:
            rows.popleft()
        span = rows[-1][0] - rows[0][0]
        if span < 0.5 * self.window_s:
            self.bias_ne = (0.0, 0.0)
            return self.bias_ne
        out = []
        pairs = list(zip(list(rows)[:-1], list(rows)[1:], strict=True))
        for k in (0, 1):
            # Trapezoid mean of the velocity against the displacement: the same interval.
            mean = sum((a[3 + k] + b[3 + k]) * (b[0] - a[0]) for a, b in pairs) / (2.0 * span)
            moved = (rows[-1][1 + k] - rows[0][1 + k]) / span
            out.append(max(-self.limit_mps, min(self.limit_mps, mean - moved)))
        self.bias_ne = (out[0], out[1])
        return self.bias_ne
