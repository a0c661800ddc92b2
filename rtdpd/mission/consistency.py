"""Telemetry consistency over windows: position against the velocity integrated over seconds.

The sample guard (:mod:`rtdpd.mission.telemetry`) compares each sample with dead reckoning from
the last good one, so a position that creeps (a walk at 0.5 m/s, a staircase of 1.5 m steps
each under its 2 m jump tolerance, an altitude that drifts) is adopted a little at a time. This
monitor keeps the *residual* of every accepted sample, ``r(t) = p(t) − ∫v dt`` (position minus
the velocity integrated on the autopilot's clock since the leg began), and checks that it
changes over any window up to ``window_s`` by no more than ``tolerance_m + growth × length``
(horizontal, 2-D; ``growth_mps`` up to ``knee_s``, ``drift_mps`` beyond) and
``height_tolerance_m + height_growth_mps × length`` (vertical). A walk or a
staircase moves the residual; a vehicle that really moves moves both sides alike. A breach
must last ``confirm_s`` (an estimator reset's announcement may come a message after its step).

The bounds are set by real PX4: on PX4 v1.15.4 SIH (tests/data) EKF2's position and velocity
disagree by up to 0.7 m in 1 s, 3.0 m in 5 s, 4.9 m in 10 s and 6.3 m in 30 s horizontally
(GPS corrections move the position, not the velocity) and 1.0 / 1.3 / 1.4 m vertically; the
defaults keep that trace 19 % below every window's bound. Live PX4 v1.15 SIH flights add the
vertical velocity's own bias: 0.15 m/s in cruise with EKF2_DRAG_CTRL = 1 (3.1 m in 20.5 s) and
0.3 m/s for minutes after boot (1.7 m in 5.6 s, PX4's own "vertical velocity unstable"), which
``height_growth_mps`` (0.15 m/s) lets pass. A sideways walk of 0.5 m/s is therefore seen after
about 14 s, one slower than about 0.25 m/s not within ``window_s``; a vertical one of 0.4 m/s in
about 4 s, one slower than ``height_growth_mps`` not at all.

Also checked:

* **Estimator resets are honoured**: a change of ``reset_counter`` (PX4's ODOMETRY counter,
  which EKF2 increments whenever it resets position, velocity or attitude) is not a fault: the
  windows start again from that sample.
* **A second source of the height** where PX4 gives one (``height_alt_m``: ALTITUDE's
  ``altitude_amsl``, EKF2's global altitude): ``height − (−down)`` must stay constant within
  ``height_tolerance_m`` (+ growth) over the same windows. On PX4 both come from the same
  EKF2, so this catches a local feed that disagrees with the global one, not an estimator
  that drifts in both.
* **PX4's own verdict** (ESTIMATOR_STATUS ``flags``): GPS glitch, accelerometer error or
  constant-position mode, or a loss of a solution bit (velocity, horizontal or vertical
  position) that was present earlier in the leg, reported for ``estimator_confirm_s`` (EKF2
  raises its glitch bit on a single failed innovation test).

What cannot be seen from the companion: a walk whose velocity agrees with it (the estimate drifts
in position and velocity together: an EKF following a spoofed or biased GPS, a slowly biased
barometer whose rate the EKF takes for a climb). Position and velocity then stay consistent,
PX4's velocity loop flies the wrong velocity itself, and only an independent source (a second
GNSS, vision, a range finder) can tell; this module does not claim to.

Pure mission logic: no I/O, no clock; times are the samples'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from rtdpd.mission.types import Sample

if TYPE_CHECKING:
    from rtdpd.config import Config

#: ESTIMATOR_STATUS flags (MAVLink ESTIMATOR_STATUS_FLAGS).
ESTIMATOR_VELOCITY_HORIZ = 2
ESTIMATOR_VELOCITY_VERT = 4
ESTIMATOR_POS_HORIZ_REL = 8
ESTIMATOR_POS_VERT_ABS = 32
ESTIMATOR_CONST_POS_MODE = 128
ESTIMATOR_GPS_GLITCH = 1024
ESTIMATOR_ACCEL_ERROR = 2048
_SOLUTION = {
    ESTIMATOR_VELOCITY_HORIZ: "horizontal velocity",
    ESTIMATOR_VELOCITY_VERT: "vertical velocity",
    ESTIMATOR_POS_HORIZ_REL: "horizontal position",
    ESTIMATOR_POS_VERT_ABS: "vertical position",
}
_BAD = {
    ESTIMATOR_GPS_GLITCH: "reports a GPS glitch",
    ESTIMATOR_ACCEL_ERROR: "reports an accelerometer error",
    ESTIMATOR_CONST_POS_MODE: "is in constant-position mode (no position aiding)",
}


@dataclass(frozen=True)
class ConsistencySettings:
    """Tolerances of :class:`ConsistencyMonitor` (``mission.consistency_*`` in the configuration)."""

    window_s: float = 30.0  # longest window checked (s)
    tolerance_m: float = 2.0  # horizontal: allowed change of position − ∫velocity over a window ...
    growth_mps: float = 0.4  # ... plus this much per second of its length up to knee_s ...
    knee_s: float = 12.0
    drift_mps: float = 0.1  # ... and this much per second beyond
    height_tolerance_m: float = 1.0  # vertical (and the second height source) ...
    height_growth_mps: float = 0.15  # ... plus this much per second of window length
    confirm_s: float = 0.3  # a breach must last this long to count
    estimator_confirm_s: float = 2.0  # PX4's estimator must report a fault this long (one innovation flickers)
    anchor_every_s: float = 0.25  # residuals kept this often (the windows' start points)


def consistency_settings(cfg: Config) -> ConsistencySettings:
    """The ``telemetry`` section of the configuration as :class:`ConsistencySettings`."""
    t = cfg.telemetry
    return ConsistencySettings(
        window_s=t.window_s, tolerance_m=t.tolerance_m, growth_mps=t.growth_mps, knee_s=t.knee_s,
        drift_mps=t.drift_mps, height_tolerance_m=t.height_tolerance_m, height_growth_mps=t.height_growth_mps,
        confirm_s=t.confirm_s,
    )  # fmt: skip


@dataclass(frozen=True)
class _Anchor:
    t_s: float  # autopilot time
    r_ne: tuple[float, float]  # horizontal residual
    r_d: float  # vertical residual
    r_alt: float | None  # second height source minus the local height


class ConsistencyMonitor:
    """Fed every sample the sample guard accepted; :meth:`check` says why the position is not
    consistent with the velocity over a window (or PX4's estimator says it is bad), else None."""

    def __init__(self, settings: ConsistencySettings | None = None) -> None:
        self.settings = settings or ConsistencySettings()
        self.resets = 0  # estimator resets honoured
        self.worst_m = 0.0  # largest horizontal window residual seen (m), for the flight's figures
        self.worst_height_m = 0.0
        self.worst_fraction = 0.0  # largest window residual as a fraction of its allowance (1: a breach)
        self._prev: Sample | None = None
        self._prev_t: float = 0.0
        self._integral = (0.0, 0.0, 0.0)  # ∫v dt since the chain began, offset so r starts at p
        self._anchors: list[_Anchor] = []
        self._breach_since: float | None = None
        self._flags_seen = 0  # solution bits present earlier in the leg
        self._estimator_bad_since: float | None = None

    @staticmethod
    def clock(sample: Sample) -> float:
        """The sample's time on the autopilot's clock where it has one, else its arrival."""
        return sample.t_s if sample.autopilot_t_s is None else sample.autopilot_t_s

    def check(self, sample: Sample) -> str | None:
        t = self.clock(sample)
        estimator = self._estimator(sample.estimator_flags)
        if estimator is None:
            self._estimator_bad_since = None
        else:
            if self._estimator_bad_since is None or t < self._estimator_bad_since:
                self._estimator_bad_since = t
            if t - self._estimator_bad_since >= self.settings.estimator_confirm_s:
                return estimator
        prev = self._prev
        reset = prev is not None and sample.reset_counter is not None and sample.reset_counter != prev.reset_counter
        same_clock = prev is not None and (prev.autopilot_t_s is None) == (sample.autopilot_t_s is None)
        if prev is None or reset or not same_clock or t <= self._prev_t:
            if reset:
                self.resets += 1
            self._restart(sample, t)
            return None
        dt = t - self._prev_t
        v0, v1 = prev.velocity_ned_mps, sample.velocity_ned_mps
        i0 = self._integral
        self._integral = (i0[0] + 0.5 * (v0[0] + v1[0]) * dt, i0[1] + 0.5 * (v0[1] + v1[1]) * dt,
                          i0[2] + 0.5 * (v0[2] + v1[2]) * dt)  # fmt: skip
        self._prev, self._prev_t = sample, t
        now = self._anchor(sample, t)
        why = self._worst(now)
        if why is None:
            self._breach_since = None
            return None
        if self._breach_since is None:
            self._breach_since = t
        return why if t - self._breach_since >= self.settings.confirm_s else None

    # ------------------------------------------------------------------ internals

    def _restart(self, sample: Sample, t: float) -> None:
        self._prev, self._prev_t = sample, t
        self._integral = sample.position_ned_m
        self._anchors = []
        self._breach_since = None
        self._anchor(sample, t)

    def _anchor(self, sample: Sample, t: float) -> _Anchor:
        p, i = sample.position_ned_m, self._integral
        alt = sample.height_alt_m
        r_alt = None if alt is None or not math.isfinite(alt) else alt + p[2]
        here = _Anchor(t, (p[0] - i[0], p[1] - i[1]), p[2] - i[2], r_alt)
        st = self.settings
        if not self._anchors or t - self._anchors[-1].t_s >= st.anchor_every_s:
            self._anchors.append(here)
            while self._anchors and t - self._anchors[0].t_s > st.window_s:
                self._anchors.pop(0)
        return here

    def _worst(self, now: _Anchor) -> str | None:
        """The breach of the window that exceeds its allowance most, named with its figures."""
        st = self.settings
        worst: tuple[float, str, float, float] | None = None  # (excess, kind, value, window length)
        for a in self._anchors:
            length = now.t_s - a.t_s
            if length <= 0.0:
                continue
            allowed = st.tolerance_m + st.growth_mps * min(length, st.knee_s)
            allowed += st.drift_mps * max(0.0, length - st.knee_s)
            allowed_v = st.height_tolerance_m + st.height_growth_mps * length
            horiz = math.hypot(now.r_ne[0] - a.r_ne[0], now.r_ne[1] - a.r_ne[1])
            vert = now.r_d - a.r_d
            self.worst_m = max(self.worst_m, horiz)
            self.worst_height_m = max(self.worst_height_m, abs(vert))
            found = [
                (horiz - allowed, "sideways", horiz),
                (abs(vert) - allowed_v, "height", vert),
            ]
            if now.r_alt is not None and a.r_alt is not None:
                d_alt = now.r_alt - a.r_alt
                found.append((abs(d_alt) - allowed_v, "second", d_alt))
            self.worst_fraction = max(self.worst_fraction, horiz / allowed, abs(vert) / allowed_v)
            for excess, kind, value in found:
                if excess > 0.0 and (worst is None or excess > worst[0]):
                    worst = (excess, kind, value, length)
        return None if worst is None else _describe(*worst[1:])

    def _estimator(self, flags: int | None) -> str | None:
        if flags is None:
            return None
        for bit, what in _BAD.items():
            if flags & bit:
                return f"PX4's estimator {what} (ESTIMATOR_STATUS flags 0x{flags:x})"
        lost = [what for bit, what in _SOLUTION.items() if self._flags_seen & bit and not flags & bit]
        self._flags_seen |= flags & sum(_SOLUTION)
        if lost:
            return f"PX4's estimator lost its {' and '.join(lost)} solution (ESTIMATOR_STATUS flags 0x{flags:x})"
        return None


def _describe(kind: str, value: float, length_s: float) -> str:
    if kind == "sideways":
        return f"position moved {value:.1f} m away from where its velocity puts it in {length_s:.1f} s"
    if kind == "height":
        way = "fell" if value > 0 else "rose"  # r_d grows when the reported down position runs ahead
        return f"reported height {way} {abs(value):.1f} m more than its vertical velocity says in {length_s:.1f} s"
    return (f"reported height disagrees with PX4's global altitude by {abs(value):.1f} m more than "
            f"{length_s:.1f} s before")  # fmt: skip
