"""A whole journey flown by the receding-horizon planner on its own reduced model.

At every interval boundary the planner sweeps from the current speed, the vehicle flies
the first decision exactly (the reduced model lands on the grid), and the process repeats
until the goal. This is what ``rtdpd plan`` prints; the 6-DOF simulator flies the same
decisions through real controllers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtdpd.errors import InvalidArgument
from rtdpd.planner.planner import ARRIVAL_TOL_M, Planner
from rtdpd.planner.sweep import PlanResult, SweepMode
from rtdpd.planner.tables import Environment


@dataclass(frozen=True)
class JourneyResult:
    """A flown profile: speed ``v_mps[k]`` and time ``t_s[k]`` at each boundary ``s_m[k]``,
    and the journey's totals."""

    lam: float
    s_m: NDArray[np.float64]
    v_mps: NDArray[np.float64]
    t_s: NDArray[np.float64]
    energy_j: float
    time_s: float
    replans: int
    final_sweeps: int
    sweep_s_max: float
    wall_s: float

    def to_json(self) -> dict[str, object]:
        """The ``rtdpd plan --json`` object."""
        return {
            "lambda": self.lam,
            "time_s": round(self.time_s, 4),
            "energy_kj": round(self.energy_j / 1000.0, 5),
            "replans": self.replans,
            "profile": [
                {"s_m": round(float(s), 6), "v_mps": round(float(v), 6)}
                for s, v in zip(self.s_m, self.v_mps, strict=True)
            ],
        }


def fly_receding_horizon(
    planner: Planner, distance_m: float, lam: float, env: Environment, v0_mps: float = 0.0
) -> JourneyResult:
    """Replan at every boundary and execute the first decision, from ``v0_mps`` to rest at the goal."""
    wall = time.perf_counter()
    if not (distance_m > 0.0):
        raise InvalidArgument(f"distance must be > 0 m, got {distance_m}")
    s = [0.0]
    v = [v0_mps]
    t = [0.0]
    energy = elapsed = 0.0
    sweep_max = 0.0
    finals = 0
    while distance_m - s[-1] > ARRIVAL_TOL_M:
        result: PlanResult = planner.replan(v[-1], distance_m - s[-1], lam, env)
        sweep_max = max(sweep_max, result.sweep_s)
        finals += result.mode is SweepMode.FINAL
        energy += float(result.stage_energy_j[0])
        elapsed += float(result.stage_time_s[0])
        s.append(s[-1] + float(result.stage_length_m[0]))
        v.append(result.decision_mps)
        t.append(elapsed)
    return JourneyResult(
        lam=lam,
        s_m=np.array(s),
        v_mps=np.array(v),
        t_s=np.array(t),
        energy_j=energy,
        time_s=elapsed,
        replans=len(s) - 1,
        final_sweeps=finals,
        sweep_s_max=sweep_max,
        wall_s=time.perf_counter() - wall,
    )
