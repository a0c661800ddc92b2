"""The flight a user gets today: PX4 mission mode's constant cruise speed, as a mission.

Same track, holds and arrival logic as :class:`TransportMission`, but no planner: speed
ramps up at the acceleration limit, cruises, and brakes on the ``v = √(2 a d)`` curve (led
by the same set-point lead, so the vehicle brakes on it rather than a second late). It is
the baseline the RTDP is measured against, flown as a hand-written offboard script flies
it: plain velocity set-points, PX4's velocity loop left to lag and fall short on its own.
"""

from __future__ import annotations

import math

from rtdpd.errors import InvalidArgument
from rtdpd.mission.transport import Event, MissionSettings, Phase, Sample, TransportMission
from rtdpd.planner import Environment, Planner


class CruiseMission(TransportMission):
    """A→B at a constant cruise speed with trapezoidal acceleration."""

    def __init__(
        self,
        planner: Planner,
        env: Environment,
        settings: MissionSettings,
        goal_ne_m: tuple[float, float],
        cruise_mps: float,
        accel_mps2: float,
    ) -> None:
        if not (math.isfinite(cruise_mps) and cruise_mps > 0 and math.isfinite(accel_mps2) and accel_mps2 > 0):
            raise InvalidArgument(f"cruise speed and acceleration must be > 0, got {cruise_mps!r}, {accel_mps2!r}")
        super().__init__(planner, env, settings, 0.5, goal_ne_m)
        self.lead = None
        self.cruise_mps = min(cruise_mps, settings.max_speed_mps)
        self.accel_mps2 = accel_mps2
        self._ramp = 0.0
        self._ramp_t: float | None = None

    def _replan(self, sample: Sample, boundary: int, s_m: float, v0: float, events: list[Event]) -> None:
        self.plan = None
        self._ramp = v0
        self._ramp_t = sample.t_s
        self._set_phase(Phase.TRANSPORT, sample.t_s, "constant-speed leg", events)

    def _check_crossings(self, sample: Sample, events: list[Event]) -> None:
        s, _ = self._along(sample)
        if self.distance_m - s <= self.settings.arrival_tolerance_m:
            self._set_phase(Phase.FINAL, sample.t_s, "at the end of the leg", events)
        if self._ramp_t is not None:
            self._ramp = min(self.cruise_mps, self._ramp + self.accel_mps2 * (sample.t_s - self._ramp_t))
            self._ramp_t = sample.t_s

    def _along_setpoint(self, s: float, v_along: float) -> tuple[float, str]:
        rem = self.distance_m - s - max(0.0, v_along) * self.settings.setpoint_lead_s
        if rem <= 0.0:
            return max(0.0, self.settings.position_kp * (self.distance_m - s)), "approaching B"
        brake = math.sqrt(2.0 * self.accel_mps2 * rem)
        if brake < self._ramp:
            self._set_phase(Phase.FINAL, self._ramp_t or 0.0, "braking for B", [])
        return min(self._ramp, brake), "cruise"
