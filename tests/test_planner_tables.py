"""Transition kinematics (Section 2.3.1), tables, normalisers and the start row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtdpd.planner import Environment, Limits, Planner, build_tables, transitions
from rtdpd.planner.tables import START_SUBDIVISION, interval_kinematics, start_row

LIMITS = Limits(max_accel_mps2=3.0, max_tilt_rad=math.radians(35.0), rise_time_s=0.5)


def test_constant_acceleration_when_the_change_fills_the_interval() -> None:
    # 5 -> 5.5 m/s over 1 m: t_ca = 2/10.5 s is shorter than the 0.5 s rise time.
    kin = interval_kinematics(5.0, 5.5, 1.0, LIMITS)
    assert bool(kin.ok)
    assert float(kin.t_acc_s) == pytest.approx(2.0 / 10.5)
    assert float(kin.accel_mps2) == pytest.approx((5.5**2 - 25) / 2.0)  # (v1² − v0²) / 2Δx
    assert not bool(interval_kinematics(5.0, 6.0, 1.0, LIMITS).ok)  # 5.5 m/s² > 3 m/s²
    assert float(kin.t_coast_s) == 0.0


def test_accelerate_then_coast_when_the_change_is_quick() -> None:
    # 1.0 -> 1.2 m/s over 4 m: the loop changes speed in its 0.5 s rise time, then coasts.
    kin = interval_kinematics(1.0, 1.2, 4.0, LIMITS)
    assert float(kin.t_acc_s) == pytest.approx(0.5)
    assert float(kin.accel_mps2) == pytest.approx(0.4)
    d_acc = 0.5 * (1.0 + 1.2) * 0.5
    assert float(kin.t_coast_s) == pytest.approx((4.0 - d_acc) / 1.2)
    # A big step saturates the acceleration limit instead of the rise time.
    kin = interval_kinematics(0.0, 2.4, 4.0, LIMITS)
    assert float(kin.t_acc_s) == pytest.approx(2.4 / 3.0)


def test_infeasible_changes() -> None:
    assert not bool(interval_kinematics(0.0, 0.0, 1.0, LIMITS).ok)  # never leaves
    assert not bool(interval_kinematics(10.0, 0.0, 1.0, LIMITS).ok)  # 50 m/s² to stop
    assert not bool(interval_kinematics(0.0, 3.0, 1.0, LIMITS).ok)  # 4.5 m/s² to start
    stop = interval_kinematics(2.0, 0.0, 1.0, LIMITS)  # stopping always uses the whole interval
    assert bool(stop.ok) and float(stop.t_acc_s) == pytest.approx(1.0) and float(stop.t_coast_s) == 0.0


def test_holding_speed_costs_cruise_power(planner: Planner, env: Environment) -> None:
    tab = planner.tables(env)
    i = 60  # 6 m/s
    assert tab.time_s[i, i] == pytest.approx(env.interval_m / 6.0)
    assert tab.energy_j[i, i] == pytest.approx(tab.cruise_power_w[i] * env.interval_m / 6.0, rel=1e-12)


def test_tables_match_the_exact_transitions(planner: Planner, env: Environment) -> None:
    tab = planner.tables(env)
    s = tab.speeds
    tr = transitions(s[:, None], s[None, :], planner.model, planner.limits, env)
    np.testing.assert_array_equal(tr.feasible, tab.feasible)
    np.testing.assert_allclose(tab.energy_j[tab.feasible], tr.energy_j[tr.feasible], rtol=1e-12)
    assert not np.isnan(tab.energy_j).any() and not np.isnan(tab.time_s).any()


def test_normalisers_keep_terms_below_one_at_hover_exchange_rate(planner: Planner, env: Environment) -> None:
    tab = planner.tables(env)
    f = tab.feasible
    assert np.max(tab.energy_j[f]) / tab.energy_norm_j < 1.0
    assert np.max(tab.time_s[f]) / tab.time_norm_s < 1.0
    assert tab.energy_norm_j / tab.time_norm_s == pytest.approx(planner.model.hover_power(env.air_density_kgm3))


def test_tables_are_cached_per_environment(planner: Planner, env: Environment) -> None:
    assert planner.tables(env) is planner.tables(env)
    windy = Environment(env.interval_m, env.air_density_kgm3, 3.0)
    assert planner.tables(windy) is not planner.tables(env)
    # Above translational-lift speeds a head wind makes cruising more expensive.
    windy_p, calm_p = planner.tables(windy).cruise_power_w[60:], planner.tables(env).cruise_power_w[60:]
    flyable = np.isfinite(windy_p)
    assert flyable.sum() > 20 and np.all(windy_p[flyable] > calm_p[flyable])


def test_start_row_from_a_measured_speed(planner: Planner, env: Environment) -> None:
    tab = planner.tables(env)
    for v in (0.0, 0.03, 4.987, 7.25, 11.99):
        v_used, e, t = start_row(tab, v)
        assert abs(v_used - v) <= tab.grid.dv_mps / (2 * START_SUBDIVISION) + 1e-12
        exact = transitions(v_used, tab.speeds, planner.model, planner.limits, env, tab.cruise_power_w)
        np.testing.assert_array_equal(np.isfinite(e), exact.feasible)
        np.testing.assert_allclose(e[exact.feasible], exact.energy_j[exact.feasible], rtol=1e-12)
        np.testing.assert_allclose(t[exact.feasible], exact.time_s[exact.feasible], rtol=1e-12)
    # Above the grid: computed exactly, not clipped.
    v_used, e, _ = start_row(tab, 12.05)
    exact = transitions(12.05, tab.speeds, planner.model, planner.limits, env, tab.cruise_power_w)
    assert v_used == 12.05
    np.testing.assert_array_equal(np.isfinite(e), exact.feasible)


def test_explicit_normalisers_are_used(env: Environment) -> None:
    from rtdpd.config import Config, replace_in

    cfg = replace_in(Config(), "planner", energy_norm_j=10000.0, time_norm_s=20.0)
    tab = Planner.from_config(cfg).tables(env)
    assert (tab.energy_norm_j, tab.time_norm_s) == (10000.0, 20.0)
    from rtdpd.errors import ConfigError

    with pytest.raises(ConfigError, match="set both energy_norm_j and time_norm_s"):
        Planner.from_config(replace_in(Config(), "planner", energy_norm_j=10000.0))


def test_build_needs_a_feasible_transition() -> None:
    from rtdpd.config import Config
    from rtdpd.errors import PlanInfeasible
    from rtdpd.planner import SpeedGrid, reduced_model

    with pytest.raises(PlanInfeasible, match="no speed change is feasible"):
        build_tables(reduced_model(Config()), SpeedGrid(5.0, 10.0), Limits(0.1, 0.001, 0.5), Environment(0.1, 1.2))
