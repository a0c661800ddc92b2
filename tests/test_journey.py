"""The receding-horizon planner over whole journeys on its reduced model."""

from __future__ import annotations

import numpy as np
import pytest

from rtdpd.config import Config, replace_in
from rtdpd.planner import (
    Environment,
    Planner,
    SweepMode,
    course_environment,
    environment_from_config,
    fly_receding_horizon,
    split_distance,
)


def test_lambda_trades_time_for_energy(planner: Planner, env: Environment) -> None:
    runs = {lam: fly_receding_horizon(planner, 250.0, lam, env) for lam in (0.7, 0.5, 0.2)}
    times = [runs[lam].time_s for lam in (0.7, 0.5, 0.2)]
    energies = [runs[lam].energy_j for lam in (0.7, 0.5, 0.2)]
    assert times[0] > times[1] > times[2]
    assert energies[0] < energies[1] < energies[2]
    for r in runs.values():
        assert r.v_mps[0] == 0.0 and r.v_mps[-1] == 0.0
        assert r.s_m[-1] == pytest.approx(250.0)
        # The final sweep takes over where stopping from top speed needs more than a horizon.
        assert r.replans == 250 and r.final_sweeps == planner.final_stages(env, 1.0) > 10
        assert np.all(r.v_mps <= 12.0)
        assert r.t_s[-1] == pytest.approx(r.time_s) and np.all(np.diff(r.t_s) > 0)


def test_receding_horizon_is_close_to_but_never_better_than_the_global_optimum(
    planner: Planner, env: Environment
) -> None:
    tab = planner.tables(env)
    for lam in (0.2, 0.7):
        rtdp = fly_receding_horizon(planner, 120.0, lam, env)
        best = planner.global_optimum(120.0, lam, env)
        j_rtdp = tab.cost(rtdp.energy_j, rtdp.time_s, lam)
        assert best.cost <= j_rtdp + 1e-9
        assert j_rtdp <= 1.05 * best.cost


@pytest.mark.parametrize("distance", [0.4, 3.0, 17.3, 60.0, 250.0])
def test_any_distance_ends_at_rest_on_the_goal(planner: Planner, env: Environment, distance: float) -> None:
    r = fly_receding_horizon(planner, distance, 0.3, env)
    assert r.s_m[-1] == pytest.approx(distance)
    assert r.v_mps[-1] == 0.0


def test_uneven_interval_gets_a_shorter_last_stage() -> None:
    cfg = replace_in(Config(), "planner", interval_m=3.12)
    pl = Planner.from_config(cfg)
    env = environment_from_config(cfg)
    assert split_distance(250.0, 3.12) == (80, pytest.approx(250.0 - 79 * 3.12))
    r = fly_receding_horizon(pl, 250.0, 0.5, env)
    assert r.replans == 80 and r.s_m[-1] == pytest.approx(250.0)


def test_split_distance() -> None:
    assert split_distance(10.0, 1.0) == (10, 1.0)
    assert split_distance(10.2, 1.0) == (10, pytest.approx(1.2))
    assert split_distance(10.7, 1.0) == (11, pytest.approx(0.7))
    assert split_distance(0.3, 1.0) == (1, pytest.approx(0.3))
    assert split_distance(0.0, 1.0) == (0, 0.0)


def test_replan_switches_to_the_final_sweep_within_the_horizon(planner: Planner, env: Environment) -> None:
    far = planner.replan(8.0, 100.0, 0.5, env)
    assert far.mode is SweepMode.HORIZON and far.stages == 10
    near = planner.replan(3.0, 6.0, 0.5, env)
    assert near.mode is SweepMode.FINAL and near.stages == 6 and near.policy_mps[-1] == 0.0
    # Beyond the horizon but within stopping reach of top speed, the final sweep already plans to B.
    reach = planner.final_stages(env, 1.0)
    assert reach > 10
    close = planner.replan(8.0, reach - 1.0, 0.2, env)
    assert close.mode is SweepMode.FINAL and close.policy_mps[-1] == 0.0
    assert planner.replan(8.0, reach + 1.0, 0.2, env).mode is SweepMode.HORIZON
    # A vehicle too fast to stop in time: the sweep starts from the fastest speed that can.
    clamped = planner.replan(11.0, 8.0, 0.5, env)
    assert clamped.status.startswith("start clamped from 11.00") and clamped.policy_mps[-1] == 0.0
    from rtdpd.errors import PlanInfeasible

    with pytest.raises(PlanInfeasible):
        planner.replan(11.0, 8.0, 0.5, env, clamp_start=False)
    with pytest.raises(ValueError, match="already reached"):
        planner.replan(0.0, 0.0, 0.5, env)


def test_each_leg_plans_for_the_wind_on_its_own_course() -> None:
    # A 4 m/s north wind (from 0°): head wind flying north, none flying east, tail wind home again.
    cfg = replace_in(Config(), "environment", wind_speed_mps=4.0, wind_from_deg=0.0)
    north = course_environment(cfg, (250.0, 0.0)).headwind_mps
    assert north > 3.0 and north == environment_from_config(cfg).headwind_mps
    assert abs(course_environment(cfg, (0.0, 250.0)).headwind_mps) < 1e-6
    assert course_environment(cfg, (-250.0, 0.0)).headwind_mps == pytest.approx(-north)
    assert course_environment(cfg, (100.0, 100.0)).headwind_mps == pytest.approx(north * 2**-0.5, abs=1e-5)
