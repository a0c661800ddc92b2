"""The RTDP sweeps of Section 2: a horizon with terminal cost (Eq. 1) and the finite-stage
sweep that ends at rest (Eq. 2, with its summation limits the right way round).

Both are forward dynamic programs over distance stages: stage 1 leaves the measured
speed (which may lie between grid states), every later stage is one min-plus product of
the cost-to-arrive vector with the banded stage-cost matrix, ``O(N_s · N_v · band)`` ≤
``O(N_s · N_v²)``. The optimal path is recovered by tracing the stored arg-mins back.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtdpd.errors import InvalidArgument, PlanInfeasible
from rtdpd.planner.tables import TransitionTables, start_row


class TerminalCost(enum.Enum):
    """The form of g(x_N) in Eq. 1."""

    TRANSITION = "transition"  # the paper: a multiple of the last transition's cost
    HOLD = "hold"  # a multiple of the cost of holding the final speed for one interval


class SweepMode(enum.Enum):
    """Which of the paper's two sweeps produced a result."""

    HORIZON = "horizon"  # Eq. 1: fixed horizon, terminal cost on the last stage
    FINAL = "final"  # Eq. 2: remaining stages only, last state v = 0


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one sweep, in the manner of scipy's ``OptimizeResult``.

    ``policy_mps[k]`` is the speed at the k-th interval boundary of the sweep
    (``policy_mps[0]`` is the start speed as resolved by the table, ``policy_mps[1]`` the
    decision to fly now).
    ``stage_length_m[k]`` is the k-th interval's length; ``stage_energy_j[k]`` and
    ``stage_time_s[k]`` are the predicted energy and time of the
    k-th interval along the policy (terminal cost excluded); ``cost`` is the minimised
    objective, terminal cost included.
    """

    policy_mps: NDArray[np.float64]
    stage_length_m: NDArray[np.float64]
    cost: float
    stage_energy_j: NDArray[np.float64]
    stage_time_s: NDArray[np.float64]
    mode: SweepMode
    lam: float
    sweep_s: float
    status: str = "optimal"

    @property
    def stages(self) -> int:
        return len(self.policy_mps) - 1

    @property
    def energy_j(self) -> float:
        return float(self.stage_energy_j.sum())

    @property
    def time_s(self) -> float:
        return float(self.stage_time_s.sum())

    @property
    def decision_mps(self) -> float:
        """The speed to command for the interval now starting."""
        return float(self.policy_mps[1])


def _check_inputs(v0_mps: float, lam: float, stage_tables: Sequence[TransitionTables]) -> None:
    if not math.isfinite(v0_mps) or v0_mps < 0.0:
        raise InvalidArgument(f"start speed must be a finite speed >= 0 m/s along track, got {v0_mps!r}")
    if not (0.0 <= lam <= 1.0):
        raise InvalidArgument(f"lambda must be within [0, 1], got {lam!r}")
    if not stage_tables:
        raise InvalidArgument("a sweep needs at least one stage")
    first = stage_tables[0]
    for tab in stage_tables[1:]:
        if tab is not first and (
            tab.grid != first.grid or (tab.energy_norm_j, tab.time_norm_s) != (first.energy_norm_j, first.time_norm_s)
        ):
            raise InvalidArgument("all stages of a sweep must share one speed grid and one pair of normalisers")


def sweep(
    v0_mps: float,
    stage_tables: Sequence[TransitionTables],
    lam: float,
    *,
    final: bool,
    terminal_factor: float = 0.0,
    terminal: TerminalCost = TerminalCost.TRANSITION,
) -> PlanResult:
    """One RTDP sweep from ``v0_mps`` over ``len(stage_tables)`` intervals.

    ``final=False``: Eq. 1 with g(x_N) = ``terminal_factor`` × the last transition's cost
    (:attr:`TerminalCost.TRANSITION`, the paper's form) or × the cost of holding the final
    speed for one more interval (:attr:`TerminalCost.HOLD`, a function of x_N alone).
    ``final=True``: Eq. 2, the last stage must end at 0 m/s.
    Raises :class:`PlanInfeasible` when no path satisfies the limits.
    """
    t_start = time.perf_counter()
    _check_inputs(v0_mps, lam, stage_tables)
    n_stages = len(stage_tables)
    by_transition = terminal is TerminalCost.TRANSITION
    scale_last = 1.0 + terminal_factor if (not final and by_transition) else 1.0

    first = stage_tables[0]
    v_start, e_row, t_row = start_row(first, v0_mps)
    cost = first.cost(e_row, t_row, lam)
    if n_stages == 1 and not final:
        cost = cost * scale_last
    back: list[NDArray[np.intp]] = []

    # One min-plus stage: cand[j, b] = cost[src(j, b)] + c(src(j, b) → j); arg-min over b.
    for s in range(1, n_stages):
        tab = stage_tables[s]
        if final and s == n_stages - 1:
            cand = cost.take(tab.band_index[0]) + tab.band_cost(lam)[0]
            k = int(cand.argmin())
            back.append(tab.band_index[0, k : k + 1])
            cost = cand[k : k + 1]
            break
        cand = cost.take(tab.band_index)
        cand += tab.band_cost(lam, scale_last if s == n_stages - 1 else 1.0)
        k = cand.argmin(axis=1)
        k += tab.band_row_base
        cost = cand.take(k)
        back.append(tab.band_index_flat.take(k))

    if final:
        end = 0
        best = float(cost[0])
    else:
        if not by_transition and terminal_factor:
            cost = cost + terminal_factor * stage_tables[-1].hold_cost(lam)
        end = int(cost.argmin())
        best = float(cost[end])
    if not np.isfinite(best):
        raise PlanInfeasible(_infeasible_message(v0_mps, stage_tables, final))

    policy, lengths, energy, elapsed = _trace_back(stage_tables, back, end, v_start, e_row, t_row)
    return PlanResult(
        policy_mps=policy,
        stage_length_m=lengths,
        cost=best,
        stage_energy_j=energy,
        stage_time_s=elapsed,
        mode=SweepMode.FINAL if final else SweepMode.HORIZON,
        lam=lam,
        sweep_s=time.perf_counter() - t_start,
    )


def _trace_back(
    stage_tables: Sequence[TransitionTables],
    back: list[NDArray[np.intp]],
    end: int,
    v_start: float,
    e_row: NDArray[np.float64],
    t_row: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The optimal path from the sweep's back-pointers: speeds at the boundaries (m/s), stage
    lengths (m), stage energy (J) and time (s), all read-only."""
    n_stages = len(stage_tables)
    first = stage_tables[0]
    # Trace back: path[k] is the grid index at boundary k (k >= 1).
    path = [end]
    for s in range(n_stages - 1, 0, -1):
        arr = back[s - 1]
        path.append(int(arr[0] if arr.size == 1 else arr[path[-1]]))
    path.reverse()
    policy = np.empty(n_stages + 1)
    policy[0] = v_start
    policy[1:] = first.speeds.take(path)
    energy = np.empty(n_stages)
    elapsed = np.empty(n_stages)
    energy[0], elapsed[0] = e_row[path[0]], t_row[path[0]]
    for s in range(1, n_stages):
        tab = stage_tables[s]
        energy[s] = tab.energy_j[path[s - 1], path[s]]
        elapsed[s] = tab.time_s[path[s - 1], path[s]]
    if all(t is first for t in stage_tables):
        lengths = np.full(n_stages, first.env.interval_m)
    else:
        lengths = np.array([t.env.interval_m for t in stage_tables])
    for column in (policy, lengths, energy, elapsed):
        column.flags.writeable = False
    return policy, lengths, energy, elapsed


def _infeasible_message(v0: float, stage_tables: Sequence[TransitionTables], final: bool) -> str:
    dist = sum(t.env.interval_m for t in stage_tables)
    lim = stage_tables[0].limits
    if final:
        return (
            f"cannot come to rest within {dist:.2f} m from {v0:.2f} m/s at {lim.max_accel_mps2:g} m/s^2 "
            f"(airframe.max_accel_mps2) and {np.degrees(lim.max_tilt_rad):.0f} deg tilt; "
            "the vehicle will overshoot the goal: move the goal further or allow more deceleration"
        )
    return (
        f"no feasible velocity profile from {v0:.2f} m/s over {dist:.2f} m: the speed is outside what the "
        f"airframe can hold or reach (grid 0..{stage_tables[0].grid.v_max_mps:g} m/s, "
        f"{lim.max_accel_mps2:g} m/s^2, {np.degrees(lim.max_tilt_rad):.0f} deg tilt)"
    )


def cost_to_arrive(
    v0_mps: float,
    stage_tables: Sequence[TransitionTables],
    lam: float,
    *,
    final: bool,
    terminal_factor: float = 0.0,
    terminal: TerminalCost = TerminalCost.TRANSITION,
) -> list[NDArray[np.float64]]:
    """Dense cost-to-arrive vectors J_k (k = 1..N) of a sweep, for plots and cross-checks.

    The same recursion as :func:`sweep` written with full ``(n, n)`` matrices: slower, and
    independent of the band layout, so tests can compare the two.
    """
    _check_inputs(v0_mps, lam, stage_tables)
    n_stages = len(stage_tables)
    _, e_row, t_row = start_row(stage_tables[0], v0_mps)
    by_transition = terminal is TerminalCost.TRANSITION
    scale_last = 1.0 + terminal_factor if (not final and by_transition) else 1.0
    cost = stage_tables[0].cost(e_row, t_row, lam) * (scale_last if n_stages == 1 else 1.0)
    out = [cost]
    for s in range(1, n_stages):
        matrix = stage_tables[s].cost_matrix(lam) * (scale_last if s == n_stages - 1 else 1.0)
        cost = (cost[:, None] + matrix).min(axis=0)
        out.append(cost)
    if final:
        last = np.full_like(out[-1], np.inf)
        last[0] = out[-1][0]
        out[-1] = last
    elif not by_transition and terminal_factor:
        out[-1] = out[-1] + terminal_factor * stage_tables[-1].hold_cost(lam)
    return out
