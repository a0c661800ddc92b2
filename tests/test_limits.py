"""PX4's limits bound the plan and the set-points; the set-points change smoothly (issue 16, item 5).

All in simulated time or without a vehicle: the limits' arithmetic, the reading with its config
fallback, the mission's set-point cap, and whole 6-DOF flights with PX4's control
(``simulate_transport``), whose vehicle clamps its set-points to MPC_XY_VEL_MAX as PX4 does.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest

from rtdpd.config import Config, load_config, replace_in
from rtdpd.mission import MissionSettings, Sample, TransportMission
from rtdpd.mission.limits import PARAMS, Px4Limits, binding_texts, bound_config
from rtdpd.mission.reference import ReferenceSmoother, mean_acceleration
from rtdpd.paper import paper_config
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.px4_limits import limits_line, read_px4_limits
from rtdpd.service.status_text import format_status
from rtdpd.sim import simulate_transport

CFG = paper_config(load_config(None))  # the rows were measured with the paper's cube (its drag)


def _logged_every_tick(cfg: Config) -> Config:
    """The simulator logs a row per mission tick (50 Hz), so the log holds every set-point."""
    return replace_in(cfg, "sim", log_rate_hz=cfg.sim.mission_rate_hz)


def _setpoint_speeds(result: Any) -> np.ndarray:
    return np.hypot(result.column("sp_north_mps"), result.column("sp_east_mps"))


# --------------------------------------------------------------------------- the limits


def test_the_default_configuration_is_within_px4s_defaults() -> None:
    bound, bindings = bound_config(CFG, Px4Limits.from_config(CFG.px4))
    assert bindings == [] and bound == CFG


def test_each_lower_limit_binds_and_says_so() -> None:
    cfg = replace_in(CFG, "px4", MPC_XY_VEL_MAX=6.0, MPC_ACC_HOR=2.0, MPC_TILTMAX_AIR=25.0, MPC_Z_VEL_MAX_UP=1.0)
    bound, bindings = bound_config(cfg, Px4Limits.from_config(cfg.px4))
    assert [b.text for b in bindings] == [
        "speed capped at 6.0 m/s by MPC_XY_VEL_MAX",
        "acceleration capped at 2.0 m/s^2 by MPC_ACC_HOR",
        "tilt capped at 25.0 deg by MPC_TILTMAX_AIR",
        "climb capped at 1.0 m/s by MPC_Z_VEL_MAX_UP",
    ]
    assert bound.planner.v_max_mps == 6.0 and bound.controller.max_speed_mps == 6.0
    assert bound.airframe.max_accel_mps2 == 2.0 and bound.airframe.max_tilt_deg == 25.0
    assert bound.controller.max_climb_mps == 1.0
    assert MissionSettings.from_config(bound, "px4").max_speed_mps == 6.0
    assert Planner.from_config(bound).grid.v_max_mps == 6.0
    assert binding_texts(bindings[:1], 6.0) == ["speed capped at 6.0 m/s by MPC_XY_VEL_MAX (the plan flies at it)"]
    assert "below it" in binding_texts(bindings[:1], 5.0)[0]


def test_an_unread_or_implausible_limit_falls_back_to_the_config_with_a_warning() -> None:
    logged: list[tuple[str, dict[str, Any]]] = []

    class Link:
        async def read_floats(self, names: tuple[str, ...]) -> dict[str, float]:
            assert names == PARAMS
            return {"MPC_XY_VEL_MAX": 6.0, "MPC_ACC_HOR": 100.0}  # the rest time out

    reading = asyncio.run(read_px4_limits(Link(), CFG, lambda event, **kw: logged.append((event, kw))))
    assert reading.limits.source["MPC_XY_VEL_MAX"] == "autopilot" and reading.limits["MPC_XY_VEL_MAX"] == 6.0
    assert reading.limits.source["MPC_ACC_HOR"] == "config" and reading.limits["MPC_ACC_HOR"] == 3.0
    warning = [kw for event, kw in logged if kw.get("level") == "warning"]
    assert len(warning) == 2 and {event for event, _ in logged} == {"link.px4_limits"}
    assert warning[1]["message"] == (
        "PX4's limits lower the plan: speed capped at 6.0 m/s by MPC_XY_VEL_MAX (planner.v_max_mps 12)"
    )
    assert "MPC_ACC_HOR (read 100, outside 2..15)" in warning[0]["missing"] and "MPC_JERK_MAX" in warning[0]["missing"]
    assert reading.config.planner.v_max_mps == 6.0
    line = limits_line({"px4_limits": reading.to_json()})
    assert line is not None and line.startswith("limits: speed capped at 6.0 m/s by MPC_XY_VEL_MAX; not read from PX4")
    assert line in format_status({"state": "idle", "reason": "ready", "px4_limits": reading.to_json()})


def test_the_lead_keeps_the_horizontal_set_point_within_the_cap_cross_track_first() -> None:
    capped = replace_in(CFG, "px4", MPC_XY_VEL_MAX=6.0)
    cfg, _ = bound_config(capped, Px4Limits.from_config(capped.px4))
    settings = MissionSettings.from_config(cfg, "px4")
    mission = TransportMission(Planner.from_config(cfg), environment_from_config(cfg), settings, 0.0, (200.0, 0.0))
    worst = 0.0
    for k in range(200):  # drifting east off the track at 1.5 m/s, flying north at 5.8 m/s
        t = k / 20
        out = mission.step(Sample(t, (5.8 * t, 1.5 * t, 0.0), (5.8, 1.5, 0.0), (0.0, 0.0, 0.0)))
        vn, ve, _ = out.setpoint.velocity_ned_mps
        worst = max(worst, math.hypot(vn, ve))
        if t > 2.0:
            assert ve < -1.0  # the correction is kept
    assert worst <= 6.0 + 1e-9


# --------------------------------------------------------------------------- whole flights


def test_mpc_xy_vel_max_6_bounds_a_lambda_0_flight_and_it_stops_at_b() -> None:
    """The row "PX4 with MPC_XY_VEL_MAX = 6": before, λ 0 planned 10.5 m/s, sent up to 12 m/s and
    passed B by 0.71 m here (0.73 m on the test vehicle)."""
    cfg = _logged_every_tick(replace_in(CFG, "px4", MPC_XY_VEL_MAX=6.0))
    result = simulate_transport(cfg, 0.0, 150.0)
    assert _setpoint_speeds(result).max() <= 6.0 + 1e-9
    assert result.max_speed_mps <= 6.0 + 0.05
    assert max(result.column("north_m")) - 150.0 <= 0.5
    assert result.final_error_m <= cfg.mission.arrival_tolerance_m


def test_set_points_change_smoothly_in_cruise_lambda_0_2_with_the_payload() -> None:
    """The row "λ 0.2 with Table 1's 0.586 kg payload": the commanded speed alternated
    11.37 ↔ 10.62 m/s every replan (0.89 m/s per tick); now at most 0.1 m/s per tick in cruise."""
    cfg = _logged_every_tick(CFG)
    result = simulate_transport(cfg, 0.2, 250.0, payload_mass_kg=0.586)
    sp = _setpoint_speeds(result)
    speed = np.hypot(result.column("v_north_mps"), result.column("v_east_mps"))
    cruise = np.flatnonzero(speed >= 0.9 * speed.max())
    cruise = cruise[(cruise > 0) & (result.column("north_m")[cruise] < 250.0 - 30.0)]  # before the stop
    assert cruise.size > 500  # about 20 s of it
    steps = np.abs(sp[cruise] - sp[cruise - 1])
    at = result.column("t_s")[cruise][steps.argmax()]
    assert steps.max() <= 0.1, f"largest step {steps.max():.3f} m/s at t = {at:.2f} s"
    accelerating = np.flatnonzero(result.column("north_m") < 30.0)[1:]
    assert np.abs(sp[accelerating] - sp[accelerating - 1]).max() <= 0.2  # the take-up of speed too
    assert result.time_s <= 28.14 * 1.01  # the time it flew before (s)


@pytest.mark.parametrize("lam", [0.2, 0.7])
def test_smoothing_keeps_the_flight_it_smooths(lam: float) -> None:
    """No slower and no less precise: the same figures as before the smoothing, within 1 %."""
    before = {0.2: 29.04, 0.7: 35.58}[lam]  # simulate's 250 m times before the smoothing (s)
    result = simulate_transport(CFG, lam, 250.0)
    assert result.time_s <= before * 1.01
    assert max(result.column("north_m")) - 250.0 <= 0.1
    assert result.final_error_m <= CFG.mission.arrival_tolerance_m


# --------------------------------------------------------------------------- the reading


def test_the_window_average_is_exact_on_constant_acceleration_and_ramps_a_step() -> None:
    edges = [0.0, 1.0, 2.0, 3.0, 4.0]
    accel = [math.sqrt(2 * 3.0 * x) for x in edges]  # 3 m/s² throughout
    assert mean_acceleration(edges, accel, 2.0, 5.0) == pytest.approx(3.0)
    step = [11.0, 11.0, 11.1, 11.1, 11.1]  # 1.1 m/s² in the second interval only
    raw = (11.1**2 - 11.0**2) / 2.0
    seen = [mean_acceleration(edges, step, x, 11.0) for x in np.arange(0.0, 3.01, 0.22)]
    assert max(seen) <= raw + 1e-9 and max(np.abs(np.diff(seen))) < 0.5 * raw


def test_the_smoother_keeps_the_speed_continuous_at_a_replan() -> None:
    smooth = ReferenceSmoother(0.2)
    smooth.update(0.0, 5.0, 0.0, False)
    offset, _ = smooth.update(0.02, 5.4, 0.0, True)  # the new profile is 0.4 m/s faster here
    assert offset == pytest.approx(-0.4)
    for k in range(2, 60):
        offset, _ = smooth.update(0.02 * k, 5.4, 0.0, False)
    assert abs(offset) < 0.01
