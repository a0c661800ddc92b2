"""One validation for every command: what the planner would reject, found before anything runs.

``load_config`` checks each key and the pure cross-checks; whether an airframe can hover and
fly at all is only known once the planner's full-interval tables are built. ``rtdpd plan``
used to find that out mid-command and ``rtdpd serve`` only after opening its socket, so the
two accepted different files. :func:`validate_config` builds what ``plan`` builds (the same
cached tables, about 10 ms once) and turns every failure into a :class:`ConfigError` naming
the key to change.
"""

from __future__ import annotations

import math

import numpy as np

from rtdpd.config import Config
from rtdpd.errors import ConfigError, InvalidArgument, PhysicsError, PlanInfeasible
from rtdpd.physics.wind import wind_speed_at
from rtdpd.planner.planner import Planner, environment_from_config
from rtdpd.planner.tables import Environment, TransitionTables

#: A horizon's summed cost above this is treated as an overflow of the explicit normalisers.
_COST_LIMIT = 1e300


def validate_config(cfg: Config) -> Config:
    """Raise for any setting the planner cannot work with; return ``cfg`` unchanged.

    A :class:`ConfigError` names the key (the file cannot be used at all). An airframe whose
    tables exist but from which no journey can even start raises :class:`PlanInfeasible`,
    which ``rtdpd plan`` has always reported with exit status 1; ``serve`` and ``simulate``
    now refuse it the same way, before they do anything else. numpy's overflow warnings are
    silenced here: extreme but in-range coefficients are reported as one error, not as
    warnings on stderr.
    """
    with np.errstate(all="ignore"):
        _validate(cfg)
    return cfg


def _validate(cfg: Config) -> None:
    planner = Planner.from_config(cfg)
    env = _environment(cfg)
    _check_hover(cfg, planner, env)
    try:
        tables = planner.tables(env)
    except (PlanInfeasible, PhysicsError, InvalidArgument) as exc:
        raise _diagnose(cfg, planner, env, exc) from exc
    _check_tables(cfg, tables)


def _environment(cfg: Config) -> Environment:
    """The planner's environment, with an absurd extrapolated wind named by its key."""
    e = cfg.environment
    try:
        wind = float(
            wind_speed_at(e.altitude_m - e.ground_elevation_m, e.wind_speed_mps, e.wind_height_m, e.hellman_exponent)
        )
        env = environment_from_config(cfg)
    except (PhysicsError, InvalidArgument) as exc:
        raise ConfigError("environment", str(exc)) from exc
    if not (math.isfinite(wind) and math.isfinite(env.headwind_mps) and math.isfinite(env.air_density_kgm3)):
        raise ConfigError(
            "environment.wind_height_m",
            f"the wind law (Eq. 26) extrapolates {e.wind_speed_mps:g} m/s at {e.wind_height_m:g} m to {wind:g} m/s "
            f"at the flight height ({e.altitude_m - e.ground_elevation_m:g} m above ground)",
        )
    return env


def _check_hover(cfg: Config, planner: Planner, env: Environment) -> None:
    """Hover power must be a finite, positive number: every cost and normaliser scales with it."""
    a = cfg.airframe
    try:
        hover = planner.model.hover_power(env.air_density_kgm3)
    except PhysicsError as exc:
        raise ConfigError("airframe.thrust_coefficient", f"cannot hover: {exc}") from exc
    if not (math.isfinite(hover) and hover > 0.0):
        raise ConfigError(
            "airframe.power_coefficient",
            f"cannot hover: Eq. 20 gives {hover:g} W with thrust_coefficient {a.thrust_coefficient:g}, "
            f"power_coefficient {a.power_coefficient:g}, power_exponent {a.power_exponent:g}",
        )


def _diagnose(cfg: Config, planner: Planner, env: Environment, exc: Exception) -> ConfigError:
    """The key most likely to blame when the full-interval tables cannot be built."""
    a, e = cfg.airframe, cfg.environment
    if env.headwind_mps != 0.0:
        calm = Environment(env.interval_m, env.air_density_kgm3, 0.0)
        try:
            planner.tables(calm)
        except (PlanInfeasible, PhysicsError, InvalidArgument):
            pass
        else:
            return ConfigError(
                "environment.wind_speed_mps",
                f"{e.wind_speed_mps:g} m/s ({env.headwind_mps:+.1f} m/s head wind at the flight height) leaves "
                f"the airframe no speed it can hold within airframe.max_tilt_deg ({a.max_tilt_deg:g} deg)",
            )
    if isinstance(exc, PhysicsError):
        if "pitch" in str(exc):
            return ConfigError(
                "airframe.mass_kg",
                f"{a.mass_kg:g} kg is too light for its drag areas: {exc}",
            )
        return ConfigError("airframe.propeller_diameter_in", f"the rotor model fails for this airframe: {exc}")
    slowest = cfg.planner.dv_mps
    try:
        pitch = float(planner.model.pitch(0.0, slowest + env.headwind_mps, env.air_density_kgm3))
    except PhysicsError:
        pitch = math.nan
    if not math.isfinite(pitch) or math.degrees(abs(pitch)) > a.max_tilt_deg:
        need = f"{math.degrees(abs(pitch)):.3g} deg" if math.isfinite(pitch) else "more tilt than the model can find"
        return ConfigError(
            "airframe.max_tilt_deg",
            f"holding even {slowest:g} m/s (planner.dv_mps) needs {need}; the limit is {a.max_tilt_deg:g} deg",
        )
    return ConfigError("airframe.max_accel_mps2", str(exc))


def _check_tables(cfg: Config, tables: TransitionTables) -> None:
    """Costs must stay finite, and some journey must be able to start from rest."""
    feasible = tables.feasible
    energy, time = tables.energy_j[feasible], tables.time_s[feasible]
    if not (np.isfinite(energy).all() and np.isfinite(time).all()):
        raise ConfigError("airframe.power_coefficient", "the energy of some speed changes is not a finite number")
    pl = cfg.planner
    e_term = float(energy.max(initial=0.0)) / tables.energy_norm_j
    t_term = float(time.max(initial=0.0)) / tables.time_norm_s
    horizon = (e_term + t_term) * (pl.horizon_stages + 1) * max(1.0, pl.terminal_cost_factor)
    if not (math.isfinite(horizon) and horizon < _COST_LIMIT):
        key = "planner.energy_norm_j" if e_term >= t_term else "planner.time_norm_s"
        raise ConfigError(key, "is so small that the cost of one horizon overflows; use auto or a larger value")
    if not feasible[0].any():
        # Every journey's first interval is at most Δx long and a shorter one only needs more
        # acceleration, so from rest nothing is reachable over any distance: plan exits 1.
        a = cfg.airframe
        raise PlanInfeasible(
            f"airframe.max_accel_mps2: no journey can start: from rest no speed of the grid is reachable over "
            f"{pl.interval_m:g} m within {a.max_accel_mps2:g} m/s^2 and {a.max_tilt_deg:g} deg of tilt; raise "
            "airframe.max_accel_mps2, lower planner.dv_mps or lengthen planner.interval_m"
        )
