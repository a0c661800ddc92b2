"""``rtdpd simulate --json``: one JSON document for all the flights of a run, like every other
``--json`` of the CLI (not one line per λ): the settings they share once, then ``runs``, one
object per λ in the order flown."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rtdpd.config import Config
from rtdpd.sim.run import GoalChange, SimResult


def simulate_document(
    cfg: Config, distance_m: float, goal_change: GoalChange | None, results: Sequence[SimResult]
) -> dict[str, Any]:
    """``{"distance_m", "airframe", "controller", "payload_kg", "wind_mps", "goal_change", "runs"}``;
    each run is ``{"lambda", "time_s", "energy_kj", ...}`` (:meth:`SimResult.to_json`)."""
    change = None
    if goal_change is not None:
        change = {"t_s": goal_change.t_s, "goal_ne_m": list(goal_change.goal_ne_m)}
    return {
        "distance_m": distance_m,
        "airframe": cfg.airframe.name,
        "controller": cfg.sim.controller,
        "payload_kg": cfg.payload.mass_kg if cfg.payload.attached else 0.0,
        "wind_mps": cfg.environment.wind_speed_mps,
        "goal_change": change,
        "runs": [{"lambda": r.lam, **r.to_json()} for r in results],
    }
