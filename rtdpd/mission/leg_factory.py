"""The legs of a flight plan built from the configuration: each leg's planner model carries the
payload or not (its mass and drag), its environment is the configured wind's head component on
the leg's course, and its tables are built before it flies (the runner calls this off its loop)."""

from __future__ import annotations

import math

from rtdpd.config import Config, replace_in
from rtdpd.mission.settings import MissionSettings
from rtdpd.mission.stepper import LegSpec
from rtdpd.mission.transport import PlanFn, TransportMission
from rtdpd.planner import Planner, course_environment


class ConfigLegs:
    """A :data:`~rtdpd.mission.stepper.LegFactory` for ``cfg``: ``planner`` is the model with the
    payload as configured (the daemon's, whose tables may exist already); the bare model is made
    on first use and kept, so a second bare leg reuses its tables."""

    def __init__(
        self, cfg: Config, settings: MissionSettings, planner: Planner, *, plan_fn: PlanFn | None = None
    ) -> None:
        self.cfg = cfg
        self.settings = settings
        self.plan_fn = plan_fn
        self._planners: dict[bool, Planner] = {cfg.payload.carried: planner}

    def planner(self, payload: bool) -> Planner:
        """The planner whose model carries the payload (``payload``, if the configuration has one) or not."""
        carried = payload and self.cfg.payload.carried
        if carried not in self._planners:
            self._planners[carried] = Planner.from_config(replace_in(self.cfg, "payload", attached=carried))
        return self._planners[carried]

    def __call__(self, spec: LegSpec) -> TransportMission:
        planner = self.planner(spec.payload)
        course = (spec.goal_ne_m[0] - spec.from_ne_m[0], spec.goal_ne_m[1] - spec.from_ne_m[1])
        dist = math.hypot(*course)
        env = course_environment(self.cfg, course if dist > 0 else spec.goal_ne_m)
        if dist > self.settings.arrival_tolerance_m:
            planner.replan(0.0, dist, spec.lam, env)  # this leg's tables, before it flies
        return TransportMission(planner, env, self.settings, spec.lam, spec.goal_ne_m, plan_fn=self.plan_fn)
