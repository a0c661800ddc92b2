"""PX4's modelled control, the mission's lead of it, and arrivals in the simulator."""

from __future__ import annotations

import math

import pytest

from rtdpd.config import Config, load_config, replace_in
from rtdpd.mission.arrival import arrival
from rtdpd.mission.response import DragTable, Px4VelocityGains, Px4VelocityLead
from rtdpd.paper import paper_config
from rtdpd.sim import simulate_transport
from rtdpd.sim.px4_control import constrain_xy, limit_tilt


def test_constrain_xy_gives_the_position_correction_priority() -> None:
    assert constrain_xy((1.0, 0.0), (2.0, 0.0), 12.0) == pytest.approx((3.0, 0.0))  # fits: the sum
    assert constrain_xy((15.0, 0.0), (0.0, 5.0), 12.0) == pytest.approx((12.0, 0.0))  # correction alone is too much
    vx, vy = constrain_xy((6.0, 0.0), (0.0, 20.0), 10.0)
    assert math.hypot(vx, vy) == pytest.approx(10.0) and vx == pytest.approx(6.0)  # all of v0, v1 fills up


def test_limit_tilt_keeps_the_direction_and_caps_the_angle() -> None:
    bx, by, bz = limit_tilt(-0.8, 0.0, 0.6, math.radians(45.0))
    assert math.degrees(math.acos(bz)) == pytest.approx(45.0)
    assert bx < 0 and by == pytest.approx(0.0) and math.hypot(bx, by, bz) == pytest.approx(1.0)
    assert limit_tilt(0.0, 0.0, 1.0, 0.5) == pytest.approx((0.0, 0.0, 1.0))


def _px4_1d(
    lead: Px4VelocityLead | None, v_ref: list[float], drag_k: float, i0: float, dt: float = 0.02
) -> list[float]:
    """PX4's horizontal PID on a point mass with linear drag ``drag_k``, set-points from ``lead`` (or v_ref)."""
    g, dt = Px4VelocityGains(), 0.02
    v = integ = a_f = 0.0
    integ = i0
    sp = 0.0
    out = []
    for k, vr in enumerate(v_ref):
        ar = (v_ref[min(k + 1, len(v_ref) - 1)] - vr) / dt
        if lead is not None:
            lead.observe(k * dt, (v, 0.0))
            sp = lead.command(vr, ar, lead.along((1.0, 0.0)))
            lead.sent((sp, 0.0))
        else:
            sp = vr
        for _ in range(4):  # PX4 at 4x the sample rate
            h = dt / 4
            a_cmd = g.p * (sp - v) + integ - g.d * a_f
            integ += g.i * (sp - v) * h
            acc = a_cmd - drag_k * v
            a_f += (acc - a_f) * 0.15
            v += acc * h
        out.append(v)
    return out


def test_the_lead_makes_pxs_loop_fly_the_reference() -> None:
    ramp = [min(8.0, 2.0 * 0.02 * k) for k in range(600)]  # 2 m/s² to 8 m/s, then cruise
    plain = _px4_1d(None, ramp, drag_k=1.0, i0=0.0)
    lead = Px4VelocityLead(Px4VelocityGains(), DragTable(lambda v: 1.0 * v, 20.0))
    led = _px4_1d(lead, ramp, drag_k=1.0, i0=0.0)
    assert abs(plain[-1] - 8.0) > 0.3  # PX4 alone (SIH's drag): short of the set-point after 12 s
    assert max(abs(a - b) for a, b in zip(led[150:], ramp[150:], strict=True)) < 0.15  # led: on the reference


def test_the_bias_absorbs_a_wrong_drag_model_and_a_wrong_start() -> None:
    hold = [5.0] * 1500
    lead = Px4VelocityLead(Px4VelocityGains(), DragTable(lambda v: 0.2 * v, 20.0), initial_ne=(1.5, 0.0))
    led = _px4_1d(lead, hold, drag_k=0.35, i0=0.0)  # 75 % more drag than modelled, integrator 1.5 off
    assert abs(led[-1] - 5.0) < 0.05


def test_a_wrong_drag_coefficient_is_learned_as_a_scale_in_steady_flight() -> None:
    # Quadratic drag 2.5 x the model's: the lead learns the scale while cruising, and the bias then
    # stands only for what the scale does not explain (an additive bias would still push at rest).
    model = DragTable(lambda v: 0.01 * v * abs(v), 20.0)
    lead = Px4VelocityLead(Px4VelocityGains(), model)
    ramp = [min(8.0, 2.0 * 0.02 * k) for k in range(1500)]
    g, dt, v, integ = Px4VelocityGains(), 0.02, 0.0, 0.0
    for k, vr in enumerate(ramp):
        lead.observe(k * dt, (v, 0.0))
        ar = (ramp[min(k + 1, len(ramp) - 1)] - vr) / dt
        sp = lead.command(vr, ar, lead.along((1.0, 0.0)))
        lead.sent((sp, 0.0))
        for _ in range(4):
            integ += g.i * (sp - v) * dt / 4
            v += (g.p * (sp - v) + integ - 0.025 * v * abs(v)) * dt / 4
    assert lead.drag_scale == pytest.approx(2.5, rel=0.05)
    assert abs(lead.bias_ne[0]) < 0.1 * lead.drag(8.0)
    assert lead.drag(4.0) == pytest.approx(2.5 * 0.01 * 16.0, rel=0.05)


@pytest.mark.parametrize("cube", [False, True])
def test_a_wrong_airframe_model_still_stops_at_b(cube: bool) -> None:
    # The default F550 model planning and leading PX4 SIH's quadrotor: 2.5 x its drag per kilogram
    # with the paper's cube, about 7 x bare. With a drag bias alone 0.81 m past B (cube); with the
    # scale learned 0.11 m (cube) and 0.0 m (bare; 0.53 m when the scale stopped at 4).
    sih = load_config(None, airframe="sih_quadx")
    model = paper_config(load_config(None)) if cube else load_config(None)
    r = simulate_transport(model, 0.7, 150.0, vehicle=sih)
    t, n, vn = r.column("t_s"), r.column("north_m"), r.column("v_north_mps")
    a = arrival(t, [(x, 0.0) for x in n], [(v, 0.0) for v in vn], (0.0, 0.0), (150.0, 0.0))
    assert a.overshoot_m <= 0.4


def test_arrival_figures() -> None:
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    pos = [(0.0, 0.0), (9.0, 0.0), (10.4, 0.0), (10.2, 0.0), (10.1, 0.0), (10.05, 0.0)]
    vel = [(5.0, 0.0), (3.0, 0.0), (0.5, 0.0), (-0.3, 0.0), (-0.1, 0.0), (0.0, 0.0)]
    a = arrival(t, pos, vel, (0.0, 0.0), (10.0, 0.0))
    assert a.overshoot_m == pytest.approx(0.4)
    assert a.first_within_s == 3.0 and a.settled_s == 4.0 and a.settle_s == 1.0


@pytest.mark.parametrize("lam", [0.2, 0.7])
def test_px4_controlled_transport_arrives_without_overshoot(lam: float) -> None:
    cfg = Config()
    assert cfg.sim.controller == "px4"
    r = simulate_transport(cfg, lam, 150.0)
    t, n, vn = r.column("t_s"), r.column("north_m"), r.column("v_north_mps")
    a = arrival(t, [(x, 0.0) for x in n], [(v, 0.0) for v in vn], (0.0, 0.0), (150.0, 0.0))
    assert a.overshoot_m <= 0.5 and r.time_s - a.first_within_s <= 3.0  # the log ends at the arrival
    paper = simulate_transport(replace_in(cfg, "sim", controller="paper"), lam, 150.0)
    assert r.time_s <= 1.1 * paper.time_s  # led, PX4's slower loop costs no time


def test_head_wind_transport_arrives() -> None:
    cfg = replace_in(Config(), "environment", wind_speed_mps=5.0)
    r = simulate_transport(cfg, 0.5, 60.0)
    assert r.final_error_m <= cfg.mission.arrival_tolerance_m
    assert r.column("north_m").max() <= 60.5


def test_holding_b_bleeds_pxs_integrator_without_moving() -> None:
    lead = Px4VelocityLead(Px4VelocityGains(), DragTable(lambda v: 1.0 * v, 20.0), initial_ne=(4.0, 0.0))
    assert lead.handback_drift_m() > 2.0  # PX4's own hold would drift over 2 m now
    v = _px4_1d(lead, [0.0] * 750, drag_k=1.0, i0=4.0)  # 15 s of holding, the copy right
    assert max(abs(x) for x in v) < 0.05  # it stays put while the integrator bleeds
    assert lead.handback_drift_m() < 0.1  # and then PX4 can hold it itself (τ = K_p/K_i = 4.5 s)
