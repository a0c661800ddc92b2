"""Physics of Sections 2.2 and 3.2-3.5 against hand calculations and published values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtdpd.config import Config, replace_in
from rtdpd.errors import PhysicsError
from rtdpd.physics import (
    G0,
    air_density,
    drag_force,
    frame_cd_area,
    headwind_component,
    hellman_exponent,
    hover_induced_velocity,
    induced_velocity,
    isa_state,
    thrust_ratio,
    wind_speed_at,
)
from rtdpd.planner import reduced_model


@pytest.mark.parametrize(
    ("altitude_m", "rho"),
    # US Standard Atmosphere 1976, geometric altitude (NASA-TM-X-74335 tables).
    [(0.0, 1.2250), (1000.0, 1.1117), (5000.0, 0.73643), (11000.0, 0.36480), (20000.0, 0.088910), (-500.0, 1.2849)],
)
def test_isa_density_matches_ussa_1976(altitude_m: float, rho: float) -> None:
    assert air_density(altitude_m) == pytest.approx(rho, rel=2e-4)


def test_isa_is_vectorised_and_bounded() -> None:
    t, p, rho = isa_state(np.array([[0.0, 1000.0], [2000.0, 3000.0]]))
    assert rho.shape == (2, 2) and np.all(np.diff(rho.ravel()) < 0)
    assert t[0, 0] == pytest.approx(288.15) and p[0, 0] == pytest.approx(101325.0)
    with pytest.raises(PhysicsError, match="altitude outside"):
        air_density(60_000.0)
    with pytest.raises(PhysicsError):
        air_density(float("nan"))


def test_wind_power_law_eq26() -> None:
    assert wind_speed_at(10.0, 3.0, 10.0, 0.18) == pytest.approx(3.0)
    assert wind_speed_at(40.0, 3.0, 10.0, 0.18) == pytest.approx(3.0 * 4**0.18)
    assert wind_speed_at(0.0, 3.0, 10.0, 0.18) == 0.0
    assert hellman_exponent("neutral-coast") == 0.18
    assert hellman_exponent("unstable-open-water") == 0.08
    assert hellman_exponent(0.25) == 0.25
    with pytest.raises(PhysicsError, match="unknown Hellman terrain"):
        hellman_exponent("moon")
    with pytest.raises(PhysicsError):
        wind_speed_at(10.0, 3.0, 0.0, 0.18)
    assert headwind_component(5.0, 0.0, 0.0) == pytest.approx(5.0)  # from the north, flying north
    assert headwind_component(5.0, 180.0, 0.0) == pytest.approx(-5.0)  # tail wind
    assert headwind_component(5.0, 90.0, 0.0) == pytest.approx(0.0, abs=1e-12)


def test_drag_eq27_and_frame_area() -> None:
    assert drag_force(10.0, 1.225, 0.12) == pytest.approx(0.5 * 1.225 * 0.12 * 100)
    assert drag_force(-10.0, 1.225, 0.12) == pytest.approx(-0.5 * 1.225 * 0.12 * 100)
    assert frame_cd_area(0.0, 1.1, 0.05, 0.1) == pytest.approx(0.055)
    assert frame_cd_area(math.pi / 2, 1.1, 0.05, 0.1) == pytest.approx(0.11)


def test_hover_power_is_eq20_by_hand(cfg: Config) -> None:
    # Eq. 20 by hand: T per rotor = m g / 6, ω = sqrt(T / k_b), P = 6 · 2e-8 · ω^3.3659.
    omega = math.sqrt(3.4 * 9.81 / 6 / 9.85e-6)
    by_hand = 6 * 2e-8 * omega**3.3659
    model = reduced_model(cfg)
    p = model.hover_power(air_density(10.0))
    assert p == pytest.approx(by_hand, rel=0.01)
    assert p == pytest.approx(577.0, rel=0.01)


def test_thrust_ratio_follows_figure_6() -> None:
    vh_rho, area = 1.2238, math.pi * (0.5 * 9.4 * 0.0254) ** 2
    t_rotor = 3.4 * G0 / 6
    assert float(thrust_ratio(0.0, 0.0, t_rotor, vh_rho, area)) == pytest.approx(1.0, abs=1e-9)
    speeds = np.linspace(1.0, 12.0, 12)
    low = thrust_ratio(speeds, np.radians(2.0), t_rotor, vh_rho, area)
    assert np.all(low > 1.0)  # low pitch: translational lift
    high = thrust_ratio(12.0, np.radians(40.0), t_rotor, vh_rho, area)
    assert high < 1.0  # high pitch and speed: thrust deficit
    pitches = np.radians(np.linspace(0.0, 40.0, 9))
    r = thrust_ratio(10.0, pitches, t_rotor, vh_rho, area)
    assert np.all(np.diff(r) < 0)  # more pitch, more deficit


def test_induced_velocity_solves_eq30() -> None:
    rng = np.random.default_rng(7)
    vh = rng.uniform(3.0, 9.0, 500)
    v = rng.uniform(0.0, 15.0, 500)
    beta = rng.uniform(-0.3, 0.8, 500)
    vi = induced_velocity(vh, v, beta)
    rhs = vh**2 / np.sqrt((v * np.cos(beta)) ** 2 + (vi + v * np.sin(beta)) ** 2)
    np.testing.assert_allclose(vi, rhs, rtol=1e-9)
    assert np.all(vi > 0)
    np.testing.assert_allclose(induced_velocity(vh, 0.0, 0.0), vh)
    assert float(hover_induced_velocity(5.0, 1.2, 0.05)) == pytest.approx(math.sqrt(5.0 / 0.12))


def test_algorithm_1_newton_equals_fixed_point(cfg: Config) -> None:
    model = reduced_model(cfg)
    rng = np.random.default_rng(3)
    a = rng.uniform(-3.0, 3.0, 2000)
    v = rng.uniform(-4.0, 14.0, 2000)
    fixed = model.pitch_fixed_point(a, v, 1.2238, tol_rad=1e-13)
    np.testing.assert_allclose(model.pitch(a, v, 1.2238), fixed, atol=1e-9)
    # Steady cruise: m g tan θ balances drag at that θ.
    theta = model.pitch(0.0, 10.0, 1.2238)
    assert model.mass_kg * G0 * math.tan(theta) == pytest.approx(float(model.drag(10.0, theta, 1.2238)), rel=1e-9)
    # No air speed: θ = atan(a / g).
    assert float(model.pitch(2.0, 0.0, 1.2238)) == pytest.approx(math.atan(2.0 / G0))


def test_thrust_deficit_is_what_makes_speed_expensive(cfg: Config) -> None:
    with_deficit = reduced_model(cfg)
    without = reduced_model(cfg, thrust_deficit=False)
    rho = 1.2238
    hover = with_deficit.hover_power(rho)
    fast_with = float(with_deficit.power(0.0, 12.0, rho)[0])
    fast_without = float(without.power(0.0, 12.0, rho)[0])
    assert without.hover_power(rho) == pytest.approx(hover)
    assert fast_with > 2.5 * hover  # deficit at high pitch and 12 m/s
    assert fast_without < 1.6 * hover  # only 1/cos θ more thrust
    # Translational lift: moderate speed costs less than hover once the deficit model is on.
    assert float(with_deficit.power(0.0, 6.0, rho)[0]) < hover


def test_linear_drag_in_the_reduced_model(cfg: Config) -> None:
    """airframe.frame_drag.linear_n_per_mps adds k V to D in Algorithm 1; 0 changes nothing."""
    rho = 1.2238
    assert float(drag_force(4.0, rho, 0.0, 2.5)) == pytest.approx(10.0)
    assert float(drag_force(-4.0, rho, 0.1, 2.5)) == pytest.approx(-10.0 - 0.5 * rho * 0.1 * 16)
    a = np.linspace(-2.0, 2.0, 9)[:, None]
    v = np.linspace(-3.0, 12.0, 16)[None, :]
    base = reduced_model(cfg)
    zero = reduced_model(replace_in(cfg, "airframe", frame_drag={"linear_n_per_mps": 0.0}))
    assert zero == base
    np.testing.assert_array_equal(zero.pitch(a, v, rho), base.pitch(a, v, rho))
    k = 1.5
    model = reduced_model(replace_in(cfg, "airframe", frame_drag={"linear_n_per_mps": k}))
    theta = model.pitch(a, v, rho)
    np.testing.assert_allclose(theta, model.pitch_fixed_point(a, v, rho, tol_rad=1e-13), atol=1e-9)
    # m a = m g tan θ − D(V, θ), D the quadratic drag plus k V.
    drag = model.drag(v, theta, rho)
    np.testing.assert_allclose(model.mass_kg * (G0 * np.tan(theta) - a), drag, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(drag - base.drag(v, theta, rho), k * v + 0 * a, rtol=1e-12)
    assert np.all((theta > base.pitch(a, v, rho)) == (v > 0))  # more tilt into the air, none at rest
    # Pure linear drag (no areas, no payload): tan θ = (a + k V / m) / g exactly.
    bare = replace_in(cfg, "airframe", frame_drag={"coefficient": 0.0, "linear_n_per_mps": k})
    bare = replace_in(bare, "payload", attached=False)
    lin = reduced_model(bare)
    np.testing.assert_allclose(lin.pitch(a, v, rho), np.arctan((a + k * v / lin.mass_kg) / G0), rtol=1e-12)
