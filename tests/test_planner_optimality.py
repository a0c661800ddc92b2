"""The sweeps are exact dynamic programs: compared with brute-force enumeration of every
path on small grids, over random λ, interval, wind, limits and start speeds."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rtdpd.config import Config
from rtdpd.errors import PlanInfeasible
from rtdpd.planner import Environment, Limits, SpeedGrid, build_tables, reduced_model, sweep
from rtdpd.planner.sweep import TerminalCost, cost_to_arrive
from rtdpd.planner.tables import start_row

N_STAGES = 5
GRID = SpeedGrid(dv_mps=1.0, v_max_mps=7.0)  # 8 velocity states


def _case(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    model = reduced_model(Config())
    limits = Limits(
        max_accel_mps2=float(rng.uniform(1.5, 8.0)),
        max_tilt_rad=math.radians(45.0),
        rise_time_s=float(rng.uniform(0.0, 1.0)),
    )
    env = Environment(
        interval_m=float(rng.uniform(0.5, 6.0)),
        air_density_kgm3=float(rng.uniform(1.0, 1.25)),
        headwind_mps=float(rng.uniform(-3.0, 3.0)),
    )
    tables = build_tables(model, GRID, limits, env)
    lam = float(rng.uniform(0.0, 1.0))
    factor = float(rng.uniform(0.0, 12.0))
    v0 = float(rng.integers(0, GRID.size)) if rng.random() < 0.5 else float(rng.uniform(0.0, GRID.v_max_mps))
    return tables, lam, factor, v0


def _enumerate(tables, v0: float, lam: float, *, final: bool, factor: float, hold: bool = False) -> float:  # type: ignore[no-untyped-def]
    _, e_row, t_row = start_row(tables, v0)
    first = tables.cost(e_row, t_row, lam)
    matrix = tables.cost_matrix(lam)
    n = GRID.size
    free = N_STAGES - 1 if final else N_STAGES
    paths = np.array(list(itertools.product(range(n), repeat=free)), dtype=np.intp)
    if final:
        paths = np.hstack([paths, np.zeros((len(paths), 1), dtype=np.intp)])
    total = first[paths[:, 0]].copy()
    last_scale = 1.0 if (final or hold) else 1.0 + factor
    for s in range(1, N_STAGES):
        step = matrix[paths[:, s - 1], paths[:, s]]
        total += step * (last_scale if s == N_STAGES - 1 else 1.0)
    if hold and not final:
        total += factor * np.diagonal(matrix)[paths[:, -1]]
    return float(total.min())


@pytest.mark.parametrize("final", [False, True], ids=["terminal-cost", "finite-stage"])
@pytest.mark.parametrize("seed", range(12))
def test_sweep_equals_exhaustive_enumeration(seed: int, final: bool) -> None:
    tables, lam, factor, v0 = _case(seed)
    best = _enumerate(tables, v0, lam, final=final, factor=0.0 if final else factor)
    if not math.isfinite(best):
        with pytest.raises(PlanInfeasible):
            sweep(v0, [tables] * N_STAGES, lam, final=final, terminal_factor=factor)
        return
    result = sweep(v0, [tables] * N_STAGES, lam, final=final, terminal_factor=factor)
    if not final:
        held = sweep(v0, [tables] * N_STAGES, lam, final=False, terminal_factor=factor, terminal=TerminalCost.HOLD)
        assert held.cost == pytest.approx(_enumerate(tables, v0, lam, final=False, factor=factor, hold=True), abs=1e-9)
    assert result.cost == pytest.approx(best, abs=1e-9, rel=0)
    # The traced-back policy really has that cost.
    idx = np.rint(result.policy_mps[1:] / GRID.dv_mps).astype(int)
    _, e_row, t_row = start_row(tables, v0)
    matrix = tables.cost_matrix(lam)
    again = tables.cost(e_row[idx[0]], t_row[idx[0]], lam)
    for s in range(1, N_STAGES):
        scale = 1.0 + factor if (s == N_STAGES - 1 and not final) else 1.0
        again += scale * matrix[idx[s - 1], idx[s]]
    assert float(again) == pytest.approx(result.cost, abs=1e-9, rel=0)
    if final:
        assert result.policy_mps[-1] == 0.0
    # The dense reference recursion agrees with the banded one.
    dense = cost_to_arrive(v0, [tables] * N_STAGES, lam, final=final, terminal_factor=factor)
    assert float(np.min(dense[-1])) == pytest.approx(result.cost, abs=1e-9, rel=0)


def test_no_feasible_path_raises_a_pilot_readable_error() -> None:
    model = reduced_model(Config())
    limits = Limits(max_accel_mps2=1.0, max_tilt_rad=math.radians(35.0), rise_time_s=0.5)
    tables = build_tables(model, SpeedGrid(0.5, 12.0), limits, Environment(1.0, 1.2238))
    with pytest.raises(PlanInfeasible, match=r"cannot come to rest within 3\.00 m from 10\.00 m/s"):
        sweep(10.0, [tables] * 3, 0.5, final=True)


def test_bad_sweep_inputs_are_rejected(planner, env) -> None:  # type: ignore[no-untyped-def]
    tabs = [planner.tables(env)] * 3
    with pytest.raises(ValueError, match="start speed"):
        sweep(-1.0, tabs, 0.5, final=True)
    with pytest.raises(ValueError, match="start speed"):
        sweep(float("nan"), tabs, 0.5, final=True)
    with pytest.raises(ValueError, match="lambda"):
        sweep(1.0, tabs, 1.5, final=True)
    with pytest.raises(ValueError, match="at least one stage"):
        sweep(1.0, [], 0.5, final=True)
