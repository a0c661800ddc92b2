"""The test vehicle's position estimate as PX4's EKF2 would get it wrong: walks, staircases, resets.

PX4 flies its own estimate: a position that drifts in the estimate moves the real vehicle the
other way wherever PX4 (or the companion, through its set-points) controls position. The
estimate here is the true position plus :attr:`EstimatorModel.offset`, which the faults grow:

* ``position_drift_mps`` — a walk (m/s, NED) of the reported position; the reported velocity
  stays the vehicle's own, so the two disagree (what a companion can see);
* ``position_step_m`` every ``position_step_every_s`` — a staircase of steps, the first at once;
* :meth:`EstimatorModel.reset` — an estimator reset: the position steps and ``reset_counter``
  (ODOMETRY's) counts it, as EKF2 announces its resets;
* ``estimator_flags`` — ESTIMATOR_STATUS flags to report instead of a healthy estimator's.

Position set-points (offboard, Hold, Land, take-off targets) are in the estimate's frame and
flown through :meth:`to_true`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.records import VehicleFaults

#: A healthy EKF2 with GPS: attitude, horizontal and vertical velocity, horizontal position
#: (relative and absolute), vertical position, and both predicted horizontal positions.
HEALTHY_FLAGS = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512

Vec = tuple[float, float, float]


class EstimatorModel:
    def __init__(self) -> None:
        self.offset: Vec = (0.0, 0.0, 0.0)
        self.reset_counter = 0
        self._next_step_sim: float | None = None
        self._last_reported: Vec = (0.0, 0.0, 0.0)

    def update(self, sim_s: float, dt: float, faults: VehicleFaults) -> None:
        """Advance the faults by one control period ``dt`` ending at ``sim_s``."""
        drift = faults.position_drift_mps
        if any(drift):
            self.offset = (self.offset[0] + drift[0] * dt, self.offset[1] + drift[1] * dt,
                           self.offset[2] + drift[2] * dt)  # fmt: skip
        every = faults.position_step_every_s
        if every <= 0.0 or not any(faults.position_step_m):
            self._next_step_sim = None
            return
        if self._next_step_sim is None:
            self._next_step_sim = sim_s
        while sim_s >= self._next_step_sim:
            step = faults.position_step_m
            self.offset = (self.offset[0] + step[0], self.offset[1] + step[1], self.offset[2] + step[2])
            self._next_step_sim += every

    def reset(self, step_m: Vec) -> None:
        """An estimator reset that moves the estimate by ``step_m`` and is announced."""
        self.offset = (self.offset[0] + step_m[0], self.offset[1] + step_m[1], self.offset[2] + step_m[2])
        self.reset_counter = (self.reset_counter + 1) & 0xFF

    def clear(self) -> None:
        """The estimate is true again (a test's clean-up, not a PX4 behaviour)."""
        self.offset = (0.0, 0.0, 0.0)
        self._next_step_sim = None

    def reported(self, true_ned: Vec) -> Vec:
        o = self.offset
        return (true_ned[0] + o[0], true_ned[1] + o[1], true_ned[2] + o[2])

    def telemetry(self, true_ned: Vec, faults: VehicleFaults) -> Vec:
        """The position telemetry reports, with the faults of the report itself: frozen at the last
        one, north NaN, or north jumped by ``jump_m``."""
        pos = self.reported(true_ned)
        if faults.freeze_position:
            return self._last_reported
        if faults.corrupt_position == "nan":
            return (math.nan, pos[1], pos[2])
        if faults.corrupt_position == "jump":
            pos = (pos[0] + faults.jump_m, pos[1], pos[2])
        self._last_reported = pos
        return pos

    def to_true(self, setpoint_ned: Vec) -> Vec:
        """A position set-point in the estimate's frame as the true position PX4 ends up flying to."""
        o = self.offset
        north, east, down = (s - d if math.isfinite(s) else s for s, d in zip(setpoint_ned, o, strict=True))
        return (north, east, down)

    @staticmethod
    def flags(faults: VehicleFaults) -> int:
        override = faults.estimator_flags
        return HEALTHY_FLAGS if override is None else int(override)
