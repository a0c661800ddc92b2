"""Mission logic: one replan per boundary on noisy, non-monotonic traces; bad telemetry;
goal and λ changes."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rtdpd.config import Config
from rtdpd.mission import (
    BoundariesPassed,
    MissionSettings,
    Phase,
    Replanned,
    Sample,
    TelemetryRejected,
    TransportMission,
)
from rtdpd.planner import Planner, environment_from_config


def _mission(lam: float = 0.5, goal: tuple[float, float] = (60.0, 0.0), **kw: object) -> TransportMission:
    cfg = Config()
    return TransportMission(
        Planner.from_config(cfg),
        environment_from_config(cfg),
        MissionSettings.from_config(cfg, "paper"),
        lam,
        goal,
        **kw,
    )


def _sample(t: float, north: float, v: float = 3.0, east: float = 0.0, down: float = -10.0) -> Sample:
    return Sample(t, (north, east, down), (v, 0.0, 0.0))


def test_one_replan_per_boundary_on_a_noisy_non_monotonic_trace() -> None:
    m = _mission(goal=(80.0, 0.0))
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 30.0, 0.02)
    north = 1.5 * t + 0.08 * rng.standard_normal(t.size)  # jitter straddles every boundary
    north[700:800] -= np.linspace(0.0, 3.0, 100)  # pushed backwards by 3 m ...
    north[800:] -= 3.0  # ... and then flying on from there
    north = np.clip(north, 0.0, 70.0)
    speed = np.gradient(north, t)  # the velocity a real estimator reports with it (the window checks compare the two)
    replans = []
    for ti, ni, vi in zip(t, north, speed, strict=True):
        out = m.step(_sample(float(ti), float(ni), float(vi)))
        replans += [e for e in out.events if isinstance(e, Replanned)]
    crossed = math.floor(np.max(north))  # Δx = 1 m boundaries passed at least once
    assert [e.boundary for e in replans] == list(range(crossed + 1))  # the start, then each boundary once
    assert m.replans == crossed + 1


def test_a_jump_over_several_boundaries_replans_once() -> None:
    m = _mission()
    m.step(_sample(0.0, 0.0))
    out = m.step(_sample(0.7, 3.5, v=7.0))  # a slow telemetry gap: 0.7 s between samples
    passed = [e for e in out.events if isinstance(e, BoundariesPassed)]
    assert len(passed) == 1 and (passed[0].first, passed[0].last) == (1, 3)
    assert [e.boundary for e in out.events if isinstance(e, Replanned)] == [3]


def test_setpoint_holds_track_and_altitude() -> None:
    m = _mission(goal=(100.0, 0.0))
    m.step(_sample(0.0, 0.0))
    sp = m.step(_sample(1.0, 3.0, east=2.0, down=-9.0)).setpoint.velocity_ned_mps
    kpp, kpz = Config().controller.position_kp, Config().controller.altitude_kp
    assert sp[0] > 0  # along track, towards B
    assert sp[1] == pytest.approx(-kpp * 2.0)  # back onto the track
    assert sp[2] == pytest.approx(kpz * (-10.0 - -9.0))  # climb back to the start altitude


@pytest.mark.parametrize(
    ("bad", "field"),
    [
        (Sample(0.1, (float("nan"), 0.0, -10.0), (0.0, 0.0, 0.0)), "north"),
        (Sample(0.1, (0.0, 0.0, -10.0), (0.0, float("inf"), 0.0)), "v_east"),
        (Sample(0.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)), "time"),
        (Sample(0.1, (500.0, 0.0, -10.0), (0.0, 0.0, 0.0)), "position"),
    ],
)
def test_bad_telemetry_is_rejected_and_the_vehicle_left_safe(bad: Sample, field: str) -> None:
    m = _mission()
    first = m.step(_sample(0.0, 0.0)).setpoint
    out = m.step(bad)
    rejected = [e for e in out.events if isinstance(e, TelemetryRejected)]
    assert rejected and rejected[0].field == field
    assert out.setpoint == first  # a short gap repeats the last set-point
    late = m.step(Sample(5.0, (float("nan"), 0.0, -10.0), (0.0, 0.0, 0.0))).setpoint
    assert late.velocity_ned_mps == (0.0, 0.0, 0.0) and late.reason.startswith("hold")


def test_goal_and_lambda_changes_replan_immediately() -> None:
    m = _mission(goal=(50.0, 0.0))
    m.step(_sample(0.0, 0.0))
    m.step(_sample(1.0, 5.0))
    m.set_goal((5.0, 40.0))  # now north-east of the vehicle
    out = m.step(_sample(1.1, 5.1))
    assert any(isinstance(e, Replanned) for e in out.events)
    assert m.unit == pytest.approx((0.0, 1.0), abs=0.01) and m.distance_m == pytest.approx(40.0, abs=0.2)
    m.set_lambda(0.9)
    out = m.step(_sample(1.2, 5.1, east=0.3))
    assert any(isinstance(e, Replanned) and e.result.lam == 0.9 for e in out.events)
    with pytest.raises(ValueError, match="lambda"):
        m.set_lambda(1.5)
    with pytest.raises(ValueError, match="goal"):
        m.set_goal((float("nan"), 0.0))


def test_hanging_planner_can_be_injected() -> None:
    calls = []

    def fake(v0: float, remaining: float, lam: float, env: object):  # type: ignore[no-untyped-def]
        calls.append((v0, remaining))
        return Planner.from_config(Config()).replan(v0, remaining, lam, environment_from_config(Config()))

    m = _mission(plan_fn=fake)
    m.step(_sample(0.0, 0.0))
    assert calls == [(3.0, 60.0)]
    assert m.phase is Phase.TRANSPORT


def test_a_failed_sweep_brakes_at_the_limit_and_never_speeds_up() -> None:
    """The fallback of a failed sweep is a stop from the speed flown now, not a top-speed profile."""
    from rtdpd.errors import PlanInfeasible

    cfg = Config()
    planner = Planner.from_config(cfg)
    calls = {"n": 0}

    def failing_after_three(v0: float, remaining: float, lam: float, env: object):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] > 3:
            raise PlanInfeasible("injected")
        return planner.replan(v0, remaining, lam, environment_from_config(cfg))

    m = _mission(goal=(200.0, 0.0), plan_fn=failing_after_three)
    a_max = cfg.airframe.max_accel_mps2
    t, north, v = 0.0, 0.0, 6.0
    speeds: list[tuple[float, float]] = []
    v_at_failure = None
    while t < 20.0:
        out = m.step(Sample(t, (north, 0.0, -10.0), (v, 0.0, 0.0)))
        sp = out.setpoint.velocity_ned_mps[0]
        if m.phase in (Phase.BRAKING, Phase.FAILED):
            v_at_failure = v if v_at_failure is None else v_at_failure
            speeds.append((t, sp))
        v = sp  # a vehicle that follows its set-points exactly
        north += v * 0.02
        t += 0.02
        if m.phase is Phase.FAILED:
            break
    assert speeds and v_at_failure is not None and speeds[0][1] <= v_at_failure + 1e-9
    for (t0, v0), (t1, v1) in itertools.pairwise(speeds):
        assert v1 <= v0 + 1e-9 or m.phase is Phase.FAILED  # only slower
        assert v0 - v1 <= a_max * (t1 - t0) + 1e-6  # at the limit, not harder
    assert m.phase is Phase.FAILED  # stopped, retried from rest, still no plan: holds there
    assert abs(m.step(Sample(t + 0.02, (north, 0.0, -10.0), (0.0, 0.0, 0.0))).setpoint.velocity_ned_mps[0]) < 0.1


def test_lambda_zero_and_one_plan_everywhere(planner: Planner, env) -> None:  # type: ignore[no-untyped-def]
    for lam in (0.0, 1.0):
        for v0 in (0.0, 3.3, 11.9):
            for remaining in (0.7, 5.0, 40.0, 300.0):
                r = planner.replan(v0, remaining, lam, env)
                assert np.all(np.isfinite(r.policy_mps)) and math.isfinite(r.cost)
