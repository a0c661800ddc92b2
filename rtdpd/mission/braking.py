"""Stopping when no plan can be had: a transport whose sweep failed brakes at the airframe's
acceleration limit, never falling back to a fast profile; and the planner model's drag, which
the PX4 lead subtracts."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtdpd.mission.response import DragTable
from rtdpd.planner import Environment, Planner


@dataclass
class Brake:
    """A stop begun when a sweep failed: from ``v0_mps`` at ``t0_s`` at the acceleration limit."""

    t0_s: float
    v0_mps: float
    reason: str
    retried: bool = False

    def speed(self, now_s: float, max_accel_mps2: float, remaining_m: float) -> float:
        """Along-track speed of the stop: down from the speed at the failure at ``max_accel``,
        and never faster than a stop at B (``remaining_m`` ahead) at that rate allows."""
        a = max_accel_mps2
        v = max(0.0, self.v0_mps - a * (now_s - self.t0_s))
        return min(v, math.sqrt(2.0 * a * max(0.0, remaining_m)))


def model_drag_table(planner: Planner, env: Environment, v_max_mps: float) -> DragTable:
    """The planner model's drag deceleration at the transport air density, level flight."""
    model = planner.model
    rho = env.air_density_kgm3

    def accel(v: float) -> float:
        pitch = model.pitch(0.0, v, rho)
        return float(model.drag(v, pitch, rho)) / model.mass_kg

    return DragTable(accel, v_max_mps + 15.0)
