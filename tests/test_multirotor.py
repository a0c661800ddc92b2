"""The 6-DOF multirotor for every rotor layout: mixer round trip, hover, torque signs."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from rtdpd.config import Config, config_from_dict, replace_in
from rtdpd.errors import ConfigError, InvalidArgument
from rtdpd.physics.atmosphere import G0
from rtdpd.sim import Environment6Dof, Multirotor, MultirotorParams
from rtdpd.sim.multirotor import CCW, CW, LAYOUTS, allocation_matrix, rotor_layout, rotor_sums

LAYOUT_KEYS = sorted(LAYOUTS)


def _config(geometry: str, count: int) -> Config:
    return replace_in(Config(), "airframe", geometry=geometry, rotor_count=count)


def _vehicle(geometry: str, count: int) -> Multirotor:
    cfg = _config(geometry, count)
    return Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s, 2 * cfg.sim.dt_s)


@pytest.mark.parametrize(("geometry", "count"), LAYOUT_KEYS)
def test_layout_is_symmetric_and_balanced(geometry: str, count: int) -> None:
    rotors = rotor_layout(geometry, count, 0.3)
    assert len(rotors) == count
    assert all(math.hypot(r.x_m, r.y_m) == pytest.approx(0.3) for r in rotors)
    # Centred, and as many rotors turn each way: equal speeds give no torque at all.
    assert sum(r.x_m for r in rotors) == pytest.approx(0.0, abs=1e-12)
    assert sum(r.y_m for r in rotors) == pytest.approx(0.0, abs=1e-12)
    assert sum(r.spin for r in rotors) == 0


def test_px4_quad_x_numbering() -> None:
    # PX4's quadrotor X: 1 front right and 2 rear left turn counter-clockwise, 3 front left and
    # 4 rear right clockwise (seen from above); y is left in this frame.
    r = rotor_layout("x", 4, 1.0)
    assert (r[0].x_m > 0 > r[0].y_m) and r[0].spin == CCW
    assert (r[1].x_m < 0 < r[1].y_m) and r[1].spin == CCW
    assert (r[2].x_m > 0 and r[2].y_m > 0) and r[2].spin == CW
    assert (r[3].x_m < 0 and r[3].y_m < 0) and r[3].spin == CW


def test_paper_hex_is_the_papers_u1_to_u4() -> None:
    """The layout reproduces Section 2.2's u₁…u₃ coefficients for rotors 1…6."""
    kb, kt, arm = 2.0, 0.1, 0.5
    cfg = Config()
    params = dataclasses.replace(MultirotorParams.from_config(cfg), k_b=kb, k_t=kt, arm_m=arm)
    veh = Multirotor(params, Environment6Dof(cfg), cfg.sim.dt_s)
    w2 = [1.0, 2.0, 3.0, 5.0, 7.0, 11.0]
    veh.omega2 = w2
    thrust, tx, ty, tz = veh.rotor_wrench()
    o1, o2, o3, o4, o5, o6 = w2
    c30, s30 = math.cos(math.radians(30)), 0.5
    assert thrust == pytest.approx(kb * sum(w2))
    assert tx == pytest.approx(arm * kb * c30 * (o1 + o2 - o4 - o5))
    assert ty == pytest.approx(arm * kb * (s30 * o1 + o6 + s30 * o5 - s30 * o2 - o3 - s30 * o4))
    assert tz == pytest.approx(kt * (o3 + o1 + o5 - o2 - o4 - o6))
    u4 = rotor_sums(params.rotors, kb, kt)(w2)[4]
    assert u4 == pytest.approx(sum(math.sqrt(w) * (-1) ** i for i, w in enumerate(w2)))  # ω₁ − ω₂ + ω₃ …


@pytest.mark.parametrize(("geometry", "count"), LAYOUT_KEYS)
def test_compiled_rotor_sums_are_the_allocation_matrix(geometry: str, count: int) -> None:
    rotors = rotor_layout(geometry, count, 0.27)
    rng = random.Random(count)
    w2 = [rng.uniform(0.0, 1.4e6) for _ in range(count)]
    matrix = allocation_matrix(rotors, 9.85e-6, 1.6e-7)
    expected = [sum(c * w for c, w in zip(row, w2, strict=True)) for row in matrix]
    expected.append(sum(r.spin * math.sqrt(w) for r, w in zip(rotors, w2, strict=True)))
    assert rotor_sums(rotors, 9.85e-6, 1.6e-7)(w2) == pytest.approx(expected, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(("geometry", "count"), LAYOUT_KEYS)
def test_mixer_round_trip(geometry: str, count: int) -> None:
    veh = _vehicle(geometry, count)
    p = veh.p
    rng = random.Random(count)
    weight = p.mass_kg * G0
    for _ in range(20):
        wrench = (
            weight * rng.uniform(0.8, 1.2),
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.05, 0.05),
        )
        veh.apply_wrench(*wrench)
        assert all(0.0 < w < p.omega_max**2 for w in veh.omega2)  # not saturated
        assert veh.rotor_wrench() == pytest.approx(wrench, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(("geometry", "count"), LAYOUT_KEYS)
def test_mixer_clips_to_the_rotor_limits(geometry: str, count: int) -> None:
    veh = _vehicle(geometry, count)
    veh.apply_wrench(10 * veh.p.max_total_thrust_n, 0.0, 0.0, 0.0)
    assert veh.omega2 == [veh.p.omega_max**2] * count
    assert veh.rotor_wrench()[0] == pytest.approx(veh.p.max_total_thrust_n)
    veh.apply_wrench(-1.0, 0.0, 0.0, 0.0)
    assert veh.omega2 == [0.0] * count


@pytest.mark.parametrize(("geometry", "count"), LAYOUT_KEYS)
def test_torques_turn_the_body_the_right_way(geometry: str, count: int) -> None:
    """Roll torque about +x raises φ̇, pitch about +y raises θ̇, and speeding up the
    clockwise rotors (seen from above) yaws the body counter-clockwise: ψ̇ > 0 (z up)."""
    weight = _vehicle(geometry, count).p.mass_kg * G0
    for axis, wrench in ((9, (weight, 0.2, 0.0, 0.0)), (10, (weight, 0.0, 0.2, 0.0))):
        veh = _vehicle(geometry, count)
        veh.apply_wrench(*wrench)
        veh.step()
        assert veh.s[axis] > 0.0
        assert abs(veh.s[19 - axis]) < 1e-6 * abs(veh.s[axis])  # the other axis: gyroscopic coupling only
    veh = _vehicle(geometry, count)
    hover = veh.omega2
    cw = [w * (1.1 if r.spin == CW else 1.0) for w, r in zip(hover, veh.p.rotors, strict=True)]
    veh.omega2 = cw
    assert veh.rotor_wrench()[3] > 0.0
    veh.step()
    assert veh.s[11] > 0.0
    ccw = [w * (1.1 if r.spin == CCW else 1.0) for w, r in zip(hover, veh.p.rotors, strict=True)]
    veh = _vehicle(geometry, count)
    veh.omega2 = ccw
    veh.step()
    assert veh.s[11] < 0.0


@pytest.mark.parametrize(("geometry", "count"), LAYOUT_KEYS)
def test_paper_controller_hovers_every_layout(geometry: str, count: int) -> None:
    """Table 1's cascade holds the point from a disturbed start (tilted, yawed, sinking)."""
    cfg = _config(geometry, count)
    veh = _vehicle(geometry, count)
    veh.s[5], veh.s[6], veh.s[7], veh.s[8] = -0.5, 0.1, -0.08, 0.3
    dt = cfg.sim.dt_s
    lowest = 0.0
    for k in range(3000):  # 6 s
        if k % 5 == 0:
            veh.velocity_control(veh.position_velocity((0.0, 0.0, 0.0)), 5 * dt)
        if k % 2 == 0:
            veh.attitude_control()
        veh.step()
        lowest = min(lowest, veh.s[2])
    n, e, d = veh.ned_position()
    assert lowest > -0.5
    assert abs(d) < 0.02 and math.hypot(n, e) < 0.3
    assert max(abs(a) for a in veh.s[6:9]) < 0.01


def test_rotor_speeds_must_match_the_rotor_count() -> None:
    veh = _vehicle("x", 4)
    with pytest.raises(InvalidArgument, match="6 rotor speeds for a 4-rotor airframe"):
        veh.omega2 = [0.0] * 6
    with pytest.raises(InvalidArgument, match="no 'paper_hex' layout for 8 rotors"):
        rotor_layout("paper_hex", 8, 0.3)


@pytest.mark.parametrize(
    ("airframe", "path", "fragment"),
    [
        ({"rotor_count": 5}, "airframe.rotor_count", "must be one of 4 (quadrotor), 6 (hexarotor), 8 (octorotor)"),
        ({"rotor_count": 12, "geometry": "x"}, "airframe.rotor_count", "got 12"),
        ({"rotor_count": 4}, "airframe.geometry", "paper_hex is the paper's six-rotor frame; for 4 rotors use x"),
        ({"geometry": "h"}, "airframe.geometry", "must be one of paper_hex, x, plus"),
    ],
)
def test_unsupported_layouts_are_config_errors(airframe: dict[str, object], path: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict({"airframe": airframe})
    assert err.value.path == path and fragment in str(err.value)


def test_motor_time_constant_is_a_first_order_lag_on_each_rotors_thrust() -> None:
    cfg = replace_in(Config(), "airframe", motor_time_constant_s=0.05)
    veh = Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s)
    hover = veh.rotor_wrench()[0]
    target = 1.5 * hover
    veh.apply_wrench(target, 0.0, 0.0, 0.0)
    assert veh.rotor_wrench()[0] == pytest.approx(hover)  # nothing moves at once
    for _ in range(25):  # 0.05 s: one time constant
        veh.step()
    reached = (veh.rotor_wrench()[0] - hover) / (target - hover)
    assert reached == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)
    veh.omega2 = [0.0] * 6  # a motor cut is instant
    assert veh.rotor_wrench()[0] == 0.0
    veh.step()
    assert veh.rotor_wrench()[0] == 0.0


def test_paper_controller_hovers_with_lagging_motors() -> None:
    cfg = replace_in(Config(), "airframe", motor_time_constant_s=0.05)
    veh = Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s, 2 * cfg.sim.dt_s)
    veh.s[6] = 0.1
    for k in range(3000):
        if k % 5 == 0:
            veh.velocity_control(veh.position_velocity((0.0, 0.0, 0.0)), 5 * cfg.sim.dt_s)
        if k % 2 == 0:
            veh.attitude_control()
        veh.step()
    assert abs(veh.ned_position()[2]) < 0.02 and abs(veh.s[6]) < 0.01


def _linear_drag_only(k: float) -> Config:
    """The F550 with its quadratic drag off and a linear k V in its place (as PX4's SIH models drag)."""
    cfg = replace_in(Config(), "airframe", frame_drag={"coefficient": 0.0, "linear_n_per_mps": k})
    return replace_in(cfg, "payload", attached=False)


def test_linear_drag_terminal_velocity() -> None:
    """Rotors off, a free fall ends at v = m g / k (SIH_KDV's documented terminal speed)."""
    k = 5.0
    cfg = _linear_drag_only(k)
    veh = Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s)
    veh.omega2 = [0.0] * veh.rotor_count
    veh.s[3] = 4.0  # and some speed north, which the same drag takes away
    for _ in range(5000):  # 10 s, 15 time constants m / k
        veh.step()
    terminal = veh.p.mass_kg * G0 / k
    assert veh.ned_velocity() == pytest.approx((0.0, 0.0, terminal), rel=1e-6, abs=1e-5)


def test_linear_drag_cruise_tilt_matches_the_planner() -> None:
    """Cruising at 6 m/s the 6-DOF vehicle leans as far as Algorithm 1 says, with linear drag."""
    from rtdpd.planner import reduced_model

    cfg = _linear_drag_only(3.0)
    veh = Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s, 2 * cfg.sim.dt_s)
    dt = cfg.sim.dt_s
    for k in range(10000):  # 20 s
        if k % 5 == 0:
            veh.velocity_control((6.0, 0.0, 0.0), 5 * dt)
        if k % 2 == 0:
            veh.attitude_control()
        veh.step()
    speed = veh.ned_velocity()[0]
    assert speed == pytest.approx(6.0, abs=0.01)
    expected = float(reduced_model(cfg).pitch(0.0, speed, veh.rho))
    assert expected == pytest.approx(math.atan(3.0 * speed / (veh.p.mass_kg * G0)), rel=1e-9)
    assert veh.s[7] == pytest.approx(expected, abs=1e-5)
    assert veh.drag_force_n() == pytest.approx(3.0 * speed, rel=1e-6)
