"""Wind learned in flight: the estimator on synthetic samples, and the closed loop offline."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fault_scenarios import TAKEOFF_M, Bench
from support import until
from support.bench import simulated_time

from rtdpd.config import Config, replace_in
from rtdpd.errors import InvalidArgument
from rtdpd.mission import MissionSettings, Sample, TransportMission, WindLearned
from rtdpd.mission.wind import AirspeedFromTilt, WindEstimator, WindSettings, specific_force_ne
from rtdpd.physics import air_density
from rtdpd.planner import Environment, Planner, environment_from_config, reduced_model
from rtdpd.sim import Environment6Dof, simulate_transport

CFG = Config()
MODEL = reduced_model(CFG)
RHO = float(air_density(CFG.environment.altitude_m))
NORTH = (1.0, 0.0)


def estimator(**kw: float) -> WindEstimator:
    return WindEstimator(WindSettings(**kw), AirspeedFromTilt(MODEL, RHO))


def steady(
    est: WindEstimator, wind: float, speed: float, seconds: float, *, t0: float = 0.0, hz: float = 30.0
) -> list[float]:
    """Fly north at ``speed`` against ``wind`` for ``seconds`` at the model's steady tilt; the announcements."""
    pitch = float(MODEL.pitch(0.0, speed + wind, RHO))  # nose down positive
    out = []
    for k in range(round(seconds * hz)):
        t = t0 + k / hz
        s = Sample(t, (speed * t, 0.0, -10.0), (speed, 0.0, 0.0), (0.0, -pitch, 0.0))
        got = est.update(s, NORTH)
        if got is not None:
            out.append(got)
    return out


def test_steady_head_wind_is_recovered_and_announced_once() -> None:
    est = estimator()
    assert steady(est, 5.0, 8.0, 10.0) == [5.0]
    assert est.estimate_mps == pytest.approx(5.0, abs=0.05)


def test_track_east_with_the_nose_east_reads_the_pitch() -> None:
    pitch = float(MODEL.pitch(0.0, 6.0 + 3.0, RHO))
    est = estimator()
    for k in range(300):
        t = k / 30
        est.update(Sample(t, (0.0, 6.0 * t, -10.0), (0.0, 6.0, 0.0), (0.0, -pitch, math.pi / 2)), (0.0, 1.0))
    assert est.announced_mps == 3.0
    # Nose north, flying east: the same force is a roll to the right.
    fn, fe = specific_force_ne((pitch, 0.0, 0.0), MODEL.gravity_mps2)
    assert fn == pytest.approx(0.0, abs=1e-9) and fe == pytest.approx(MODEL.gravity_mps2 * math.tan(pitch))


def test_accelerations_are_gated() -> None:
    est = estimator()
    for k in range(300):  # accelerating at 2 m/s² with a tilt that would read as a storm
        t = k / 30
        est.update(Sample(t, (t * t, 0.0, -10.0), (2.0 * t, 0.0, 0.0), (0.0, -0.6, 0.0)), NORTH)
    assert est.steady_s == 0.0 and est.estimate_mps is None and est.announced_mps == 0.0


def test_a_gust_moves_the_estimate_little_and_announces_nothing() -> None:
    est = estimator(tau_s=3.0)
    assert steady(est, 5.0, 8.0, 10.0) == [5.0]
    assert steady(est, 12.0, 8.0, 0.5, t0=10.0) == []  # a half-second gust of 12 m/s
    assert est.estimate_mps is not None and est.estimate_mps < 5.0 + 0.375
    assert steady(est, 5.0, 8.0, 5.0, t0=10.5) == []


def test_announcements_are_stepped_with_hysteresis() -> None:
    est = estimator(step_mps=0.5)
    assert steady(est, 5.2, 8.0, 10.0) == [5.0]
    assert steady(est, 5.3, 8.0, 10.0, t0=10.0) == []  # within the hysteresis of 5.0
    assert steady(est, 5.6, 8.0, 20.0, t0=20.0) == [5.5]


def test_implausible_winds_are_rejected_and_the_estimate_capped() -> None:
    est = estimator(max_mps=10.0)
    assert steady(est, 25.0, 2.0, 5.0) == []
    assert est.rejected > 0 and est.estimate_mps is None
    est = estimator(max_mps=10.0)
    assert steady(est, 11.5, 2.0, 10.0) == [10.0]


def fly_with_autopilot(
    est: WindEstimator, true_wind: float, px4_wind: float, speed: float, seconds: float, *, attitude: bool = True
) -> list[float]:
    """Fly north at ``speed`` in ``true_wind`` (the tilt says so) while PX4's WIND_COV says ``px4_wind``."""
    pitch = float(MODEL.pitch(0.0, speed + true_wind, RHO))
    out = []
    for k in range(round(seconds * 30)):
        t = k / 30
        att = (0.0, -pitch, 0.0) if attitude else None
        got = est.update(Sample(t, (speed * t, 0.0, -10.0), (speed, 0.0, 0.0), att, wind_ne_mps=(-px4_wind, 0.0)),
                         NORTH)  # fmt: skip
        if got is not None:
            out.append(got)
    return out


def test_the_autopilots_wind_is_used_where_the_tilt_agrees() -> None:
    est = estimator()
    # The tilt's 4.0 until PX4's can be checked against a tau of steady flight, then PX4's.
    assert fly_with_autopilot(est, 4.0, 4.5, 8.0, 10.0) == [4.0, 4.5]
    assert est.source == "autopilot" and est.autopilot_rejected is None and est.notes == []


def test_the_autopilots_wind_is_not_taken_unchecked() -> None:
    est = estimator()  # no attitude: nothing to check PX4's figure against
    assert fly_with_autopilot(est, 0.0, 4.0, 8.0, 10.0, attitude=False) == []
    assert est.announced_mps == 0.0 and "not used yet" in str(est.autopilot_rejected)


def test_px4s_biased_wind_in_still_air_is_refused() -> None:
    """Real PX4 v1.15.4 SIH, EKF2_DRAG_CTRL 1, still air: WIND_COV read 5.2-5.6 m/s. The tilt says 0."""
    est = estimator()
    learned = fly_with_autopilot(est, 0.0, 5.5, 6.0, 60.0)
    assert learned == [] and est.announced_mps == 0.0 and abs(est.estimate_mps or 0.0) < 0.5
    assert est.source == "tilt" and "disagrees with the tilt's +0.0 m/s" in str(est.autopilot_rejected)
    notes = est.notes
    assert len(notes) == 1 and not notes[0].used and notes[0].autopilot_mps == pytest.approx(5.5)
    report = est.report()
    assert report["autopilot_mps"] == 5.5 and report["headwind_mps"] == 0.0 and report["source"] == "tilt"
    # Peaks of 8.3 m/s change nothing either.
    assert fly_with_autopilot(est, 0.0, 8.3, 6.0, 5.0) == []


def test_an_unflyable_autopilot_wind_is_refused_and_every_estimate_capped() -> None:
    est = estimator()
    assert est.flyable_mps == pytest.approx(float(AirspeedFromTilt(MODEL, RHO)(MODEL.gravity_mps2 * math.tan(
        math.radians(est.settings.max_tilt_deg)))))  # fmt: skip
    fly_with_autopilot(est, 0.0, est.flyable_mps + 3.0, 2.0, 10.0)
    assert "beyond the" in str(est.autopilot_rejected) and est.announced_mps == 0.0
    capped = estimator(max_mps=40.0, max_tilt_deg=10.0)
    steady(capped, 0.9 * capped.flyable_mps, 0.5, 20.0)
    assert abs(capped.estimate_mps or 0.0) <= capped.flyable_mps + 1e-9


def test_the_verdict_is_announced_once_per_change() -> None:
    est = estimator()
    fly_with_autopilot(est, 0.0, 5.0, 6.0, 20.0)
    assert [n.used for n in est.notes] == [False]
    est.notes.clear()
    fly_with_autopilot(est, 0.0, 0.5, 6.0, 20.0)  # PX4's estimate converged: taken again
    assert [n.used for n in est.notes] == [True] and est.source == "autopilot"


def test_settings_are_checked() -> None:
    with pytest.raises(InvalidArgument):
        WindSettings(tau_s=0.0)


WORLD = replace_in(CFG, "environment", wind_speed_mps=5.0)  # 5 m/s head wind at the flight height


def test_closed_loop_learns_the_wind_and_saves_energy() -> None:
    learn = replace_in(CFG, "mission", learn_wind=True)
    blind = simulate_transport(CFG, 0.5, 100.0, world=WORLD)
    learned = simulate_transport(learn, 0.5, 100.0, world=WORLD)
    assert blind.winds_learned == []
    assert learned.winds_learned and abs(learned.winds_learned[-1][1] - 5.0) <= 0.5
    assert learned.energy_j < 0.95 * blind.energy_j
    assert learned.final_error_m <= CFG.mission.arrival_tolerance_m


def test_a_learned_environment_is_flown_from_the_next_replan_without_a_set_point_jump() -> None:
    cfg = replace_in(CFG, "mission", learn_wind=True)
    planner = Planner.from_config(cfg)
    env = environment_from_config(cfg)
    mission = TransportMission(planner, env, MissionSettings.from_config(cfg, "px4"), 0.5, (50.0, 0.0))
    pitch = float(MODEL.pitch(0.0, 3.0 + 5.0, RHO))
    events = []
    for k in range(300):  # 3 m/s north against 5 m/s: steady, but for the plan's own commands
        t = k / 30
        out = mission.step(Sample(t, (3.0 * t, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, -pitch, 0.0)))
        events += [e for e in out.events if isinstance(e, WindLearned)]
        if events:
            break
    assert [e.headwind_mps for e in events] == [5.0] and mission.env is env
    learned = events[0].env
    assert learned == Environment(env.interval_m, env.air_density_kgm3, 5.0)
    mission.set_environment(learned)
    before = mission.step(Sample(t + 1 / 30, (3.0 * t + 0.1, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, -pitch, 0.0)))
    assert mission.env is env  # not before the next boundary
    replans = mission.replans
    k = 1
    while mission.replans == replans:
        k += 1
        s = Sample(t + k / 30, (3.0 * t + 0.1 * k, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, -pitch, 0.0))
        out = mission.step(s)
    assert mission.env is learned and mission.lead is not None
    assert mission.lead.headwind_ne == (5.0, 0.0)
    # The lead's bias took the model's drag change: the set-point moves by the new plan only.
    assert abs(out.setpoint.velocity_ned_mps[0] - before.setpoint.velocity_ned_mps[0]) < 0.5  # 1.6 unshifted


def test_calm_air_learns_no_wind() -> None:
    learn = replace_in(CFG, "mission", learn_wind=True)
    calm = simulate_transport(CFG, 0.5, 60.0)
    r = simulate_transport(learn, 0.5, 60.0)
    assert r.winds_learned == [] and r.energy_j == calm.energy_j


@pytest.mark.parametrize("source", ["tilt", "autopilot"])
@simulated_time
async def test_daemon_learns_the_test_vehicles_wind(tmp_path: Path, source: str) -> None:
    """The daemon's config knows no wind; the vehicle flies in 5 m/s (at 10 m), reporting it in
    WIND_COV or not: the learned head wind is logged and close to the wind at the flight height."""
    overrides = {"mission": {"learn_wind": True}}
    kw = {"headwind_mps": 5.0, "wind_estimate": source == "autopilot"}
    async with Bench(tmp_path, overrides=overrides, vehicle_kw=kw) as b:
        await b.start((100.0, 0.0), 0.5)
        await until(lambda: not b.daemon.sm.active, 90.0, "the mission to end")
        summary = b.daemon.last_summary
        assert summary is not None and summary["outcome"] == "arrived", b.daemon.reason
        learned = b.log.named("wind.learned")
        assert learned and all(f["step_mps"] == 0.5 and f["source"] == source for f in learned)
        truth = -Environment6Dof(b.cfg, 5.0).at(TAKEOFF_M)[1]  # air moving south: a head wind flying north
        assert abs(learned[-1]["headwind_mps"] - truth) <= 1.0
        assert b.log.named("wind.tables_failed") == [] and b.log.tracebacks == 0
