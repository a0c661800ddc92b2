"""PX4's own behaviour honoured (issue 16, item 10), in simulated time: the test vehicle's mode
after disarming, the daemon's decision to make such a vehicle ready on the ground, and the
hold at B's hand-back once settled."""

from __future__ import annotations

import math

import pytest

from rtdpd.config import Config, replace_in
from rtdpd.io.link import VehicleSnapshot
from rtdpd.mission import MissionSettings, Phase, Sample, TransportMission
from rtdpd.mission.arrival import SettledAtB, StopIntegral, VelocityBias
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.ground_mode import GroundModeReset, offboard_on_ground
from rtdpd.sim.vehicle import Mode, TestVehicle
from rtdpd.sim.vehicle import px4 as px4_wire
from rtdpd.sim.vehicle.link import mavlink

CFG = Config()


def _snap(mode: str = "OFFBOARD", *, armed: bool = False, in_air: bool = False, vd: float = 0.0) -> VehicleSnapshot:
    sample = Sample(10.0, (0.0, 0.0, 0.0), (0.0, 0.0, vd))
    return VehicleSnapshot(10.0, 1.0, sample, mode, mode_t_s=9.9, armed=armed, in_air=in_air)


def test_offboard_disarmed_on_the_ground_is_recognised_and_nothing_else() -> None:
    assert offboard_on_ground(_snap())
    assert not offboard_on_ground(_snap(armed=True))  # armed: the mode is PX4's or the pilot's
    assert not offboard_on_ground(_snap(in_air=True))  # never in the air
    assert not offboard_on_ground(_snap(vd=2.0))  # falling or climbing: not at rest on the ground
    assert not offboard_on_ground(_snap("HOLD"))
    stale = VehicleSnapshot(10.0, 1.0, Sample(10.0, (0, 0, 0), (0, 0, 0)), "OFFBOARD")  # no heartbeat yet
    assert not offboard_on_ground(stale)


def test_the_reset_is_rate_limited() -> None:
    r = GroundModeReset(retry_s=5.0)
    assert r.due(_snap(), 100.0) and not r.due(_snap(), 104.0) and r.due(_snap(), 105.5)
    assert not r.due(_snap("HOLD"), 200.0)


@pytest.mark.virtual  # an offline vehicle in simulated time
def test_vehicle_shows_offboard_after_a_land_from_offboard_and_is_not_armable() -> None:
    """PX4 v1.15's UserModeIntention: disarming returns to the last user mode that allows arming."""
    v = TestVehicle(CFG, None, warmup_s=0.0)
    v.params["COM_DISARM_LAND"].value = 0.5
    v.hover((0.0, 0.0, -2.0), Mode.HOLD)
    v.offboard((0.0, 0.0, 0.0))  # a set-point first, as PX4 requires
    assert v.mode_change_from_gcs(Mode.OFFBOARD) == px4_wire.ACCEPTED  # the companion's switch
    v.mode_change_from_gcs(Mode.LAND)  # Land prevents arming: not remembered
    v.advance(30.0)
    assert not v.armed and v.landed and v.mode is Mode.OFFBOARD
    assert v.mode_log[-1].reason == "disarmed (landed)"
    health = v._message(mavlink.MAVLINK_MSG_ID_SYS_STATUS).onboard_control_sensors_health
    assert not health & px4_wire.PREARM_CHECK  # "armable not OK" until someone switches it
    v.mode_change_from_gcs(Mode.HOLD)
    health = v._message(mavlink.MAVLINK_MSG_ID_SYS_STATUS).onboard_control_sensors_health
    assert health & px4_wire.PREARM_CHECK


@pytest.mark.virtual
def test_a_hold_ended_by_hold_then_land_disarms_into_hold() -> None:
    v = TestVehicle(CFG, None, warmup_s=0.0)
    v.params["COM_DISARM_LAND"].value = 0.5
    v.hover((0.0, 0.0, -2.0), Mode.OFFBOARD)
    v.mode_change_from_gcs(Mode.HOLD)
    v.mode_change_from_gcs(Mode.LAND)
    v.advance(30.0)
    assert not v.armed and v.mode is Mode.HOLD


def test_settled_at_b_counts_unbroken_time_only() -> None:
    s = SettledAtB(0.3, 0.2)
    assert s.update(0.0, 0.2, 0.1) == 0.0 and s.update(1.5, 0.25, 0.1) == 1.5
    assert s.update(1.6, 0.35, 0.1) == 0.0  # left the tolerance
    assert s.update(2.0, 0.1, 0.5) == 0.0  # too fast
    assert s.update(2.1, 0.1, 0.1) == 0.0 and s.update(3.1, 0.1, 0.1) == 1.0
    assert s.update(3.2, math.nan, 0.0) == 0.0


def test_the_hand_back_at_b_comes_after_the_dwell_not_at_the_cap() -> None:
    """At B with PX4's integrator still holding 0.5 m of drift: the copy's own criterion (0.1 m)
    would wait ln 5 x K_p/K_i = 7.2 s; settled for the dwell, the arrival tolerance is enough."""
    cfg = replace_in(CFG, "mission", handback_dwell_s=2.0)
    planner = Planner.from_config(cfg)
    mission = TransportMission(planner, environment_from_config(cfg), MissionSettings.from_config(cfg, "px4"), 0.5,
                               (0.1, 0.0))  # fmt: skip
    mission.step(Sample(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    lead = mission.lead
    assert lead is not None and mission.phase in (Phase.ARRIVING, Phase.ARRIVED)
    g = lead.gains
    lead.integral_ne = [0.5 * g.xy_p * g.p, 0.0]
    ready_at = None
    for k in range(1, 30 * 8):
        t = k / 30
        mission.step(Sample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        if mission.handback_ready:
            ready_at = t
            break
    assert ready_at is not None and 2.0 <= ready_at < 4.0, ready_at
    assert 0.1 < lead.handback_drift_m() <= 0.3 + 1e-9


def _hold(integral: StopIntegral | None, bias_mps: float, seconds: float = 30.0) -> float:
    """A proportional hold (K_p 1/s) on a vehicle whose velocity estimate reads ``bias_mps`` too
    high and whose velocity loop lags 1.1 s (PX4 SIH): the cross-track offset left (m)."""
    x, v_est, dt = 0.5, 0.0, 1 / 30
    for k in range(round(seconds / dt)):
        err = -x
        sp = 1.0 * err + (integral.update(k * dt, 0.0, err, along=False)[1] if integral else 0.0)
        v_est += dt / 1.1 * (sp - v_est)
        x += (v_est - bias_mps) * dt
    return x


def test_the_stop_integral_removes_the_offset_a_biased_velocity_leaves() -> None:
    assert abs(_hold(None, 0.45)) == pytest.approx(0.45, abs=0.02)  # bias / K_p: the SITL's 0.5 m beside B
    assert abs(_hold(StopIntegral(), 0.45)) < 0.05
    assert abs(_hold(StopIntegral(), 0.0)) < 0.02  # and it leaves an unbiased hold alone
    clamp = StopIntegral(limit_mps=0.2)
    _hold(clamp, 0.45)
    assert clamp.cross_mps == pytest.approx(0.2)


def test_the_velocity_bias_is_the_velocity_the_position_does_not_show() -> None:
    b = VelocityBias(window_s=2.0)
    for k in range(120):  # flying north at 3 m/s by the position, reported 3.4 north and 0.5 east
        t = k / 30
        got = b.update(t, (3.0 * t, 0.0), (3.4, 0.5))
    assert got == pytest.approx((0.4, 0.5), abs=1e-6)
    assert b.update(10.0, (0.0, 0.0), (0.0, 0.0)) == (0.0, 0.0)  # after a gap: too little window yet
    clamp = VelocityBias(limit_mps=0.3)
    for k in range(120):
        clamp.update(k / 30, (0.0, 0.0), (2.0, -2.0))
    assert clamp.bias_ne == pytest.approx((0.3, -0.3))


def _hold_with_bias(bias_mps: float, correct: bool, seconds: float = 20.0) -> float:
    """The stop's cross-track law on a vehicle whose velocity estimate reads ``bias_mps`` high
    (lag 1.1 s): with the bias taken out of damping and added to the set-point, or not."""
    est = VelocityBias()
    x, v_est, dt = 0.5, 0.0, 1 / 30
    for k in range(round(seconds / dt)):
        b = est.update(k * dt, (0.0, x), (0.0, v_est))[1] if correct else 0.0
        sp = -1.0 * x + b
        v_est += dt / 1.1 * (sp - v_est)
        x += (v_est - bias_mps) * dt
    return x


def test_flying_the_positions_velocity_holds_b_despite_the_bias() -> None:
    assert abs(_hold_with_bias(0.45, False)) == pytest.approx(0.45, abs=0.02)
    assert abs(_hold_with_bias(0.45, True)) < 0.05
    assert abs(_hold_with_bias(0.0, True)) < 0.02


def test_status_says_which_wind_is_flown_and_why_px4s_is_refused() -> None:
    from rtdpd.service.status_text import format_status

    status = {"state": "transport", "reason": "horizon sweep", "lambda": 0.5, "goal_ne_m": [250.0, 0.0],
              "wind": {"headwind_mps": 0.0, "source": "tilt", "autopilot_rejected":
                       "PX4's wind +5.5 m/s disagrees with the tilt's +0.1 m/s (by > 1.5 m/s)"}}  # fmt: skip
    text = format_status(status)
    assert "wind 0.0 m/s head (tilt)" in text and "PX4's wind +5.5 m/s disagrees" in text


def test_the_ground_station_hears_the_wind_verdicts() -> None:
    from rtdpd.service.ground import MAX_TEXT, mission_text

    refused = mission_text("wind.autopilot", {"used": False, "autopilot_mps": 5.5, "tilt_mps": 0.1})
    learned = mission_text("wind.learned", {"headwind_mps": 2.0, "source": "tilt"})
    assert refused == "rtdpd: PX4 wind 5.5 m/s refused, tilt says 0.1" and len(refused) <= MAX_TEXT
    assert learned == "rtdpd: wind 2 m/s head (tilt)"
