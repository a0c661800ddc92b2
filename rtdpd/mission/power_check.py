"""Are the power readings plausible? Each reading judged before it is counted.

Pure: readings and PX4's own figures in, a verdict out; no clock, no I/O. The daemon feeds it
every tick (rtdpd/service/power_watch.py); a rejected reading is never counted as energy, is
named in the journal and status, and marked in the flight log.

* **range** from the airframe: above ``power.max_power_factor`` x the power at full thrust
  (hover power x ``max_thrust_ratio`` ^ (exponent / 2), the propulsion model's law), or in the
  air below ``power.min_power_factor`` x the hover power for ``power.disagree_after_s`` (a
  multirotor cannot fly on less; stopping a climb dips below it for a moment);
* **PX4's own current**, where PX4 reports one (BATTERY_STATUS current >= 0) and the sensor
  is not PX4 itself: apart by more than both ``power.px4_current_tolerance_a`` and
  ``power.px4_current_tolerance_pct`` for ``power.disagree_after_s``;
* **stale**: no reading for ``power.stale_after_s``: the sensor is lost.

PX4's remaining charge is the last word on the energy count (ReserveWatch, energy_budget.py):
a count that says the reserve breaks while PX4's charge says it does not is never acted on.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from rtdpd.config import PowerConfig
from rtdpd.physics.trim import ReducedModel


def watts(p: float) -> str:
    """A power a pilot reads at a glance: 312 W, 2.4 kW, 100 MW."""
    a = abs(p)
    for scale, unit in ((1e9, "GW"), (1e6, "MW"), (1e3, "kW")):
        if a >= scale:
            return f"{p / scale:.3g} {unit}"
    return f"{p:.0f} W"


@dataclass(frozen=True)
class PowerBounds:
    """The plausible electrical power of one airframe (W)."""

    hover_w: float
    full_w: float  # at full thrust (max_thrust_ratio x the weight)
    max_w: float  # above it: implausible
    min_air_w: float  # in the air, below it: implausible

    @classmethod
    def from_model(cls, model: ReducedModel, rho_kgm3: float, cfg: PowerConfig) -> PowerBounds:
        hover = model.hover_power(rho_kgm3)
        full = hover * model.max_thrust_ratio ** (0.5 * model.power_exponent)  # P ∝ T^(e/2)
        return cls(hover, full, cfg.max_power_factor * full, cfg.min_power_factor * hover)


@dataclass(frozen=True)
class Judgement:
    accepted: bool
    reason: str | None = None  # why rejected (names the figure and the key)
    kind: str | None = None  # "range", "px4", "stale", "none"


#: A sensor reading is held against PX4's current only when the two were taken this close.
ALIGN_S = 0.25


class PowerCheck:
    """One sensor's readings over time. ``compare_px4``: the sensor is not PX4's own
    BATTERY_STATUS (a serial sensor), so its current is held against PX4's: each new PX4
    sample against the sensor's reading nearest in time (within ``ALIGN_S``); apart on every
    PX4 sample for ``disagree_after_s`` (two samples at least), the sensor's readings are
    rejected until a PX4 sample agrees again."""

    def __init__(self, bounds: PowerBounds, cfg: PowerConfig, *, compare_px4: bool, started_s: float) -> None:
        self.bounds = bounds
        self.cfg = cfg
        self.compare_px4 = compare_px4
        self.started_s = started_s
        self.rejected = 0  # readings rejected so far
        self._last_t: float | None = None
        self._low_since: float | None = None
        self._recent: deque[tuple[float, float]] = deque(maxlen=64)  # the sensor's (t, current)
        self._px4_t: float | None = None  # the last PX4 sample compared
        self._apart_since: float | None = None
        self._apart_n = 0
        self._px4_reason: str | None = None  # a disagreement that has lasted

    def stale(self, now_s: float, reading_t_s: float | None) -> Judgement | None:
        """The sensor lost (no reading for ``stale_after_s``), or None."""
        limit = self.cfg.stale_after_s
        since = self.started_s if reading_t_s is None else reading_t_s
        age = now_s - since
        if age <= limit:
            return None
        what = "no reading yet" if reading_t_s is None else f"no reading for {age:.1f} s"
        return Judgement(False, f"power sensor lost: {what} (power.stale_after_s {limit:g} s); the energy count "
                                "uses the model", "stale")  # fmt: skip

    def judge(
        self, t_s: float, voltage_v: float | None, current_a: float | None, *,
        in_air: bool, px4_current_a: float | None = None, px4_t_s: float | None = None,
    ) -> Judgement:  # fmt: skip
        """One reading (taken at ``t_s``); PX4's newest current and when it came. A missing
        value (None) is not judged: it counts nothing."""
        new = t_s != self._last_t
        self._last_t = t_s
        if new and current_a is not None:
            self._recent.append((t_s, current_a))
        verdict = self._range(t_s, voltage_v, current_a, in_air)
        if verdict.accepted and self.compare_px4:
            verdict = self._against_px4(px4_current_a, px4_t_s)
        if not verdict.accepted and new:
            self.rejected += 1
        return verdict

    def _range(self, t_s: float, v: float | None, i: float | None, in_air: bool) -> Judgement:
        if v is None or i is None:
            return Judgement(True)
        b, cfg = self.bounds, self.cfg
        p = v * i
        reading = f"{watts(p)} ({v:.1f} V x {i:.4g} A)"
        if not math.isfinite(p) or p > b.max_w:
            return Judgement(False, f"power sensor reads {reading}, above {watts(b.max_w)} ({cfg.max_power_factor:g} "
                                    f"power.max_power_factor x the airframe's {watts(b.full_w)} at full thrust): "
                                    "rejected", "range")  # fmt: skip
        if not (in_air and p < b.min_air_w):
            self._low_since = None
            return Judgement(True)
        # Stopping a climb cuts the thrust for a moment: too low to fly only when it lasts.
        self._low_since = t_s if self._low_since is None else self._low_since
        if t_s - self._low_since >= cfg.disagree_after_s:
            return Judgement(False, f"power sensor reads {reading} in the air, below {watts(b.min_air_w)} "
                                    f"({cfg.min_power_factor:g} power.min_power_factor x the airframe's "
                                    f"{watts(b.hover_w)} hover power) for {t_s - self._low_since:.1f} s "
                                    "(power.disagree_after_s): rejected", "range")  # fmt: skip
        return Judgement(True)

    def _against_px4(self, px4_a: float | None, px4_t: float | None) -> Judgement:
        if px4_a is None or px4_t is None or not (math.isfinite(px4_a) and px4_a >= 0.0):
            self._apart_since, self._apart_n, self._px4_reason = None, 0, None  # PX4 reports none: no say
            return Judgement(True)
        if px4_t != self._px4_t and self._recent:
            t, i = min(self._recent, key=lambda r: abs(r[0] - px4_t))
            if abs(t - px4_t) <= ALIGN_S:
                self._px4_t = px4_t
                self._compare(i, px4_a, px4_t)
        if self._px4_reason is None:
            return Judgement(True)
        return Judgement(False, self._px4_reason, "px4")

    def _compare(self, i: float, px4_a: float, px4_t: float) -> None:
        cfg = self.cfg
        if abs(i - px4_a) <= max(cfg.px4_current_tolerance_a, cfg.px4_current_tolerance_pct / 100.0 * px4_a):
            self._apart_since, self._apart_n, self._px4_reason = None, 0, None
            return
        self._apart_since = px4_t if self._apart_since is None else self._apart_since
        self._apart_n += 1
        lasted = px4_t - self._apart_since
        if self._apart_n >= 2 and lasted >= cfg.disagree_after_s:
            self._px4_reason = (
                f"power sensor reads {i:.4g} A, PX4 {px4_a:.1f} A: apart by more than "
                f"{cfg.px4_current_tolerance_a:g} A (power.px4_current_tolerance_a) and "
                f"{cfg.px4_current_tolerance_pct:g} % (power.px4_current_tolerance_pct) on {self._apart_n} of PX4's "
                f"readings over {lasted:.1f} s: rejected"
            )
