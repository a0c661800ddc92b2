"""Per-leg accounting of a flight plan: each leg's time and its share of the mission's energy
counters, reported with the field names of the daemon's summary (its ``legs`` list).

The counters (measured and model-predicted energy, each with the seconds it covered) are the
runner's; it hands their newest values to :meth:`LegBook.account`, and a leg snapshots them
when it begins and when it ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rtdpd.mission.transport import TransportMission

#: (energy J, covered s) of a counter.
Counter = tuple[float, float]


@dataclass
class LegRecord:
    """One leg flown: its mission, payload and the counters at its start and end."""

    index: int
    name: str
    mission: TransportMission
    payload: bool
    mass_kg: float
    started_s: float
    measured0: Counter
    predicted0: Counter
    arrived_s: float | None = None
    ended_s: float | None = None
    measured1: Counter | None = None
    predicted1: Counter | None = None
    released: bool | None = None  # the release at this leg's drop (None: not asked)
    note: str | None = None
    lambdas: list[float] = field(default_factory=list)  # λ as flown: the first, then every change

    def figures(self, now_s: float, measured: Counter, predicted: Counter) -> dict[str, object]:
        """The summary's leg fields (``measured``/``predicted``: the counters now, for a leg still flying)."""
        end = self.ended_s if self.ended_s is not None else now_s
        m1 = self.measured1 if self.measured1 is not None else measured
        p1 = self.predicted1 if self.predicted1 is not None else predicted
        t = max(0.0, end - self.started_s)
        measured_j, measured_s = m1[0] - self.measured0[0], m1[1] - self.measured0[1]
        predicted_j, predicted_s = p1[0] - self.predicted0[0], p1[1] - self.predicted0[1]
        measured_ok = t > 0 and measured_s >= 0.9 * t  # the sensor covered (nearly) all of it
        m = self.mission
        rem = m.remaining_m
        return {
            "leg": self.name,
            "lambda": m.lam,
            "lambdas": list(self.lambdas),
            "time_s": round(t, 3),
            "arrived_after_s": round(self.arrived_s - self.started_s, 3) if self.arrived_s is not None else None,
            "energy_measured_j": round(measured_j, 1) if measured_ok else None,
            "energy_predicted_j": round(predicted_j, 1) if predicted_s > 0 else None,
            "payload": self.payload,
            "mass_kg": round(self.mass_kg, 4),
            "released": self.released,
            "goal_ne_m": list(m.goal_rel),
            "remaining_m": round(rem, 3) if math.isfinite(rem) else None,
            "replans": m.replans,
            "note": self.note,
        }


class LegBook:
    """The legs of one mission, in order, and the newest counter values."""

    def __init__(self) -> None:
        self.legs: list[LegRecord] = []
        self.measured: Counter = (0.0, 0.0)
        self.predicted: Counter = (0.0, 0.0)

    def account(self, measured: Counter | None = None, predicted: Counter | None = None) -> None:
        """The counters' newest values (call at every tick that adds to them)."""
        if measured is not None:
            self.measured = measured
        if predicted is not None:
            self.predicted = predicted

    @property
    def current(self) -> LegRecord | None:
        return self.legs[-1] if self.legs else None

    def begin(self, t_s: float, index: int, name: str, mission: TransportMission, *, payload: bool) -> LegRecord:
        rec = LegRecord(index, name, mission, payload, mission.planner.model.mass_kg, t_s, self.measured,
                        self.predicted, lambdas=[mission.lam])  # fmt: skip
        self.legs.append(rec)
        return rec

    def end(self, t_s: float) -> LegRecord | None:
        """Freeze the current leg's figures (once); the leg ended, or None if none was open."""
        rec = self.current
        if rec is None or rec.ended_s is not None:
            return None
        rec.ended_s, rec.measured1, rec.predicted1 = t_s, self.measured, self.predicted
        return rec

    def figures(self, now_s: float) -> list[dict[str, object]]:
        """Every leg's summary fields, as the daemon's summary ``legs``."""
        return [leg.figures(now_s, self.measured, self.predicted) for leg in self.legs]
