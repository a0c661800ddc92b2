"""Telemetry you can trust, or none: the check every position sample passes before it steers.

A sample is rejected when a value is not finite, when time does not advance, when the
position stands still while the velocity says the vehicle moved (a frozen estimator or
feed), or when it lies away from where the velocity integrated since the last good sample
puts the vehicle (a jump). The reference is dead reckoning from the last *good* sample, so a
false position is never adopted later however long it persists; only a position that agrees
with the vehicle's own velocity is. :meth:`TelemetryGuard.fault` says, for a clock reading,
whether good telemetry has been missing for longer than ``stale_after_s`` and why; the
daemon then commands Hold, and PX4's own estimator holds the vehicle.

Two clocks: consistency between samples is judged on the autopilot's clock (``autopilot_t_s``,
PX4's stamp) where the samples carry it, so samples that a stalled companion receives late and
in a burst keep their true spacing and never read as a jump; "no news" is judged on this
computer's clock, by when the newest good sample was *valid* (its autopilot stamp mapped onto
the arrival clock through the smallest link delay seen), and a sample that arrives more than
``stale_after_s`` after it was valid (queued) is rejected as old. An estimator reset PX4
announces (``reset_counter``) is not a jump: the new position is taken as the reference.
Over windows of seconds the :class:`~rtdpd.mission.consistency.ConsistencyMonitor` checks the
accepted positions against their integrated velocity (walks, staircases of small steps,
altitude drift); its verdict is final for the leg (:meth:`TelemetryGuard.fault` at once).

No I/O and no clock of its own: times are the samples' and the caller's.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from rtdpd.mission.consistency import ConsistencyMonitor, ConsistencySettings
from rtdpd.mission.types import Sample

#: Autopilot time over which the smallest arrival − stamp is taken (s).
OFFSET_WINDOW_S = 2.0
_NAMES = ("time", "north", "east", "down", "v_north", "v_east", "v_down")


@dataclass(frozen=True)
class GuardSettings:
    """Tolerances of :class:`TelemetryGuard` (``mission.*`` in the configuration)."""

    stale_after_s: float = 1.0  # no good sample this long: a fault
    position_tolerance_m: float = 2.0  # allowed distance from the dead-reckoned position ...
    position_tolerance_growth_mps: float = 0.5  # ... growing this much per second since the last good sample
    frozen_after_m: float = 0.5  # unchanged position while the velocity integrates to this: frozen
    consistency: ConsistencySettings | None = None  # window checks (None: the defaults)


@dataclass(frozen=True)
class Rejection:
    """Why one sample was not used: the field at fault and what is wrong with it."""

    t_s: float
    field: str
    reason: str

    def __str__(self) -> str:
        return f"{self.field} {self.reason}"


class TelemetryGuard:
    """Accepts or rejects samples one by one; see the module docstring."""

    def __init__(self, settings: GuardSettings | None = None) -> None:
        self.settings = settings or GuardSettings()
        self.last_good: Sample | None = None
        self.last_rejection: Rejection | None = None
        self.rejected = 0
        self._last_seen: Sample | None = None  # newest sample with finite values, good or not
        self._dead_reckoned: tuple[float, float, float] | None = None
        self._unchanged_since: tuple[float, float, float] | None = None  # position when it stopped changing
        self._unchanged_m = 0.0  # distance the velocity integrated while the position did not change
        self.consistency = ConsistencyMonitor(self.settings.consistency)
        self.inconsistent: Rejection | None = None  # the window checks' verdict: no position trusted after it
        # (autopilot stamp, arrival − stamp) of the last OFFSET_WINDOW_S of autopilot time: the smallest is the
        # link delay plus the clocks' offset, followed as the clocks' rates differ (a SITL slower than real time)
        self._offsets: deque[tuple[float, float]] = deque()
        self._offset_s: float | None = None
        self.last_good_valid_s: float | None = None  # when the last good sample was valid, on the arrival clock

    def check(self, sample: Sample) -> Rejection | None:
        """None when ``sample`` can steer the vehicle; otherwise why not (and it is counted)."""
        if self.inconsistent is not None:
            self.rejected += 1
            self.last_rejection = Rejection(sample.t_s, self.inconsistent.field, self.inconsistent.reason)
            return self.last_rejection
        problem = self._problem(sample)
        if problem is None:
            verdict = self.consistency.check(sample)
            if verdict is not None:
                self.inconsistent = Rejection(sample.t_s, "position", verdict)
                self.rejected += 1
                self.last_rejection = self.inconsistent
                return self.last_rejection
            self.last_good = sample
            self.last_good_valid_s = self._valid_s(sample)
            self._dead_reckoned = sample.position_ned_m
            self.last_rejection = None
            return None
        self.rejected += 1
        self.last_rejection = Rejection(sample.t_s, *problem)
        return self.last_rejection

    def fault(self, now_s: float) -> str | None:
        """Why no trustworthy position has arrived for more than ``stale_after_s`` before
        ``now_s``, or None while telemetry is good."""
        if self.inconsistent is not None:
            return f"position telemetry is inconsistent: {self.inconsistent.reason}"
        good = self.last_good
        valid = self.last_good_valid_s
        age = math.inf if good is None or valid is None else now_s - valid
        if age <= self.settings.stale_after_s:
            return None
        rej = self.last_rejection
        if rej is not None and (good is None or rej.t_s > good.t_s):
            return f"no trustworthy position for {age:.1f} s: {rej}"
        if good is None:
            return "no position telemetry"
        return f"no position telemetry for {age:.1f} s"

    # ------------------------------------------------------------------ internals

    def _valid_s(self, sample: Sample) -> float:
        """When ``sample`` was valid on the arrival clock: its autopilot stamp plus the smallest
        (arrival − stamp) seen, never later than its arrival."""
        if sample.autopilot_t_s is None or self._offset_s is None:
            return sample.t_s
        return min(sample.t_s, sample.autopilot_t_s + self._offset_s)

    def _observe_offset(self, stamp_s: float, offset_s: float) -> None:
        q = self._offsets
        while q and q[-1][1] >= offset_s:
            q.pop()  # never the minimum again
        q.append((stamp_s, offset_s))
        while q[0][0] < stamp_s - OFFSET_WINDOW_S:
            q.popleft()
        self._offset_s = q[0][1]

    @staticmethod
    def _clock(sample: Sample, prev: Sample) -> tuple[float, float]:
        """(previous, this) time on the autopilot's clock when both have it, else on arrival."""
        if sample.autopilot_t_s is not None and prev.autopilot_t_s is not None:
            return prev.autopilot_t_s, sample.autopilot_t_s
        return prev.t_s, sample.t_s

    def _problem(self, sample: Sample) -> tuple[str, str] | None:
        values = (sample.t_s, *sample.position_ned_m, *sample.velocity_ned_mps)
        for name, v in zip(_NAMES, values, strict=True):
            if not math.isfinite(v):
                return (name, f"is not a finite number ({v!r})")
        prev = self._last_seen
        if prev is not None:
            t0, t1 = self._clock(sample, prev)
            if t1 <= t0:
                return ("time", f"did not advance ({t1:.3f} s after {t0:.3f} s)")
        if sample.autopilot_t_s is not None:
            self._observe_offset(sample.autopilot_t_s, sample.t_s - sample.autopilot_t_s)
            late = sample.t_s - self._valid_s(sample)
            if late > self.settings.stale_after_s:
                self._last_seen = sample
                return ("time", f"is {late:.1f} s old on the autopilot's clock (it was queued)")
        self._last_seen = sample
        if prev is None or self.last_good is None or self._dead_reckoned is None:
            return None
        if sample.reset_counter is not None and sample.reset_counter != prev.reset_counter:
            self._unchanged_since, self._unchanged_m = None, 0.0
            return None  # PX4 announced an estimator reset: its new position is the reference
        t0, t1 = self._clock(sample, prev)
        dt = t1 - t0
        # Dead reckoning: the trapezoid of the two velocities, from the last good position on.
        step = tuple(0.5 * (a + b) * dt for a, b in zip(prev.velocity_ned_mps, sample.velocity_ned_mps, strict=True))
        north, east, down = (p + d for p, d in zip(self._dead_reckoned, step, strict=True))
        self._dead_reckoned = (north, east, down)
        moved = math.dist(sample.position_ned_m, prev.position_ned_m)
        st = self.settings
        if moved < 1e-4:
            if self._unchanged_since is None:
                self._unchanged_since, self._unchanged_m = sample.position_ned_m, 0.0
            self._unchanged_m += math.hypot(*step)
            if self._unchanged_m > st.frozen_after_m:
                return (
                    "position",
                    f"is frozen: unchanged while the velocity says {self._unchanged_m:.1f} m were flown",
                )
        else:
            self._unchanged_since, self._unchanged_m = None, 0.0
        assert self._dead_reckoned is not None
        error = math.dist(sample.position_ned_m, self._dead_reckoned)
        good = self.last_good
        t_good = good.autopilot_t_s if sample.autopilot_t_s is not None and good.autopilot_t_s is not None else good.t_s
        allowed = st.position_tolerance_m + st.position_tolerance_growth_mps * (t1 - t_good)
        if error > allowed:
            return ("position", f"jumped {error:.1f} m from where the velocity puts the vehicle")
        return None
