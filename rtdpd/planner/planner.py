"""The planner as the rest of rtdpd uses it: settings from config, tables from a cache,
and the choice between the horizon sweep and the final, finite-stage sweep."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtdpd.config import Config
from rtdpd.errors import ConfigError, InvalidArgument, PlanInfeasible
from rtdpd.physics.atmosphere import air_density
from rtdpd.physics.trim import ReducedModel
from rtdpd.physics.wind import headwind_component, wind_speed_at
from rtdpd.planner.sweep import PlanResult, TerminalCost, sweep
from rtdpd.planner.tables import Environment, Limits, SpeedGrid, TransitionTables, build_tables

#: Remaining distance below which the goal counts as reached (m).
ARRIVAL_TOL_M = 1e-6


def reduced_model(cfg: Config, *, payload_mass_kg: float | None = None, thrust_deficit: bool = True) -> ReducedModel:
    """The reduced translational model for an airframe, its payload and its rotors."""
    a, p = cfg.airframe, cfg.payload
    mass = a.mass_kg + (p.carried_mass_kg if payload_mass_kg is None else payload_mass_kg)
    return ReducedModel(
        mass_kg=mass,
        rotor_count=a.rotor_count,
        thrust_coefficient=a.thrust_coefficient,
        power_coefficient=a.power_coefficient,
        power_exponent=a.power_exponent,
        disc_area_m2=a.disc_area_m2,
        max_thrust_ratio=a.max_thrust_ratio,
        frame_drag_coefficient=a.frame_drag.coefficient,
        frame_frontal_area_m2=a.frame_drag.frontal_area_m2,
        frame_top_area_m2=a.frame_drag.top_area_m2,
        payload_cd_area_m2=p.cd_area_m2,
        frame_linear_drag_n_per_mps=a.frame_drag.linear_n_per_mps,
        thrust_deficit=thrust_deficit,
    )


def environment_from_config(cfg: Config, track_deg: float = 0.0, interval_m: float | None = None) -> Environment:
    """ρ at the transport altitude and the head wind there (Eq. 26), for a course flown."""
    env = cfg.environment
    height_agl = env.altitude_m - env.ground_elevation_m
    wind = wind_speed_at(height_agl, env.wind_speed_mps, env.wind_height_m, env.hellman_exponent)
    return Environment(
        interval_m=cfg.planner.interval_m if interval_m is None else interval_m,
        air_density_kgm3=round(float(air_density(env.altitude_m)), 6),
        headwind_mps=round(headwind_component(float(wind), env.wind_from_deg, track_deg), 6),
    )


def course_environment(cfg: Config, leg_ne_m: tuple[float, float], interval_m: float | None = None) -> Environment:
    """The environment of a leg flown along ``leg_ne_m`` (metres north, east): the configured
    wind's head component on that course, so a leg east in a north wind plans for none and the
    way back from B plans for the tail wind the way out was a head wind."""
    north, east = leg_ne_m
    track = math.degrees(math.atan2(east, north)) % 360.0 if math.hypot(north, east) > 0 else 0.0
    return environment_from_config(cfg, track_deg=track, interval_m=interval_m)


def split_distance(distance_m: float, interval_m: float) -> tuple[int, float]:
    """Intervals to the goal: (count, length of the last one).

    All but the last are ``interval_m`` long. A remainder under half an interval is
    merged into the last interval (so it is 1–1.5 Δx), a longer one becomes its own.
    """
    if not (distance_m > ARRIVAL_TOL_M):
        return 0, 0.0
    full = math.floor(distance_m / interval_m + 1e-9)
    rem = distance_m - full * interval_m
    if rem <= 1e-9 * interval_m:
        return full, interval_m
    if full == 0:
        return 1, rem
    if rem < 0.5 * interval_m:
        return full, interval_m + rem
    return full + 1, rem


@functools.lru_cache(maxsize=64)
def stoppable_sets(full: TransitionTables, last: TransitionTables) -> tuple[NDArray[np.bool_], ...]:
    """``sets[r]``: grid states from which rest at the goal is reachable in exactly r intervals.

    Computed backwards on feasibility alone until it stops changing; ``sets[-1]`` then
    holds for every larger r. ``last`` is the table of the journey's final interval.
    """
    n = full.grid.size
    rest = np.zeros(n, dtype=bool)
    rest[0] = True
    sets = [rest, last.feasible[:, 0].copy()]
    while len(sets) < 3 or not np.array_equal(sets[-1], sets[-2]):
        sets.append((full.feasible & sets[-1][None, :]).any(axis=1))
        if len(sets) > 100_000:  # pragma: no cover - the sets are monotone after r = 2
            break
    for arr in sets:
        arr.flags.writeable = False
    return tuple(sets)


@dataclass(frozen=True)
class Planner:
    """RTDP planner for one airframe and settings; pure apart from its table cache."""

    model: ReducedModel
    grid: SpeedGrid
    limits: Limits
    horizon_stages: int
    terminal_factor: float
    terminal: TerminalCost = TerminalCost.TRANSITION
    norms: tuple[float, float] | None = None

    @classmethod
    def from_config(cls, cfg: Config, *, payload_mass_kg: float | None = None, thrust_deficit: bool = True) -> Planner:
        a, pl = cfg.airframe, cfg.planner
        norms = None
        if pl.energy_norm_j is not None or pl.time_norm_s is not None:
            if pl.energy_norm_j is None or pl.time_norm_s is None:
                raise ConfigError("planner.energy_norm_j", "set both energy_norm_j and time_norm_s, or neither")
            norms = (pl.energy_norm_j, pl.time_norm_s)
        return cls(
            model=reduced_model(cfg, payload_mass_kg=payload_mass_kg, thrust_deficit=thrust_deficit),
            grid=SpeedGrid(pl.dv_mps, pl.v_max_mps),
            limits=Limits(a.max_accel_mps2, math.radians(a.max_tilt_deg), a.velocity_rise_time_s),
            horizon_stages=pl.horizon_stages,
            terminal_factor=pl.terminal_cost_factor,
            terminal=TerminalCost(pl.terminal_cost),
            norms=norms,
        )

    def tables(self, env: Environment) -> TransitionTables:
        """Tables for a full interval in this environment (built once, then cached)."""
        return build_tables(self.model, self.grid, self.limits, env, self.norms)

    def cruise_speed(self, env: Environment, lam: float) -> float:
        """The steady ground speed (m/s) of least cost per metre for λ, on the speed grid: what
        a long leg settles to beyond any horizon, λ·P(v)/(Eₙ v) + (1−λ)/(Tₙ v) at its least
        (0 when no speed above rest can be held)."""
        t = self.tables(env)
        v = t.speeds[1:]
        per_m = t.cost(t.cruise_power_w[1:] / v, 1.0 / v, lam)
        if not np.isfinite(per_m).any():
            return 0.0
        return float(v[int(np.argmin(per_m))])

    def final_lengths(self, remaining_m: float, interval_m: float, v0_mps: float) -> list[float]:
        """Interval lengths from here to the goal (see :func:`split_distance`).

        A vehicle (nearly) at rest cannot stop in the interval it starts, so a goal within
        one interval of it is split into two halves: speed up, then stop.
        """
        count, last = split_distance(remaining_m, interval_m)
        if count == 1 and v0_mps < self.grid.dv_mps:
            return [0.5 * last, 0.5 * last]
        return [interval_m] * (count - 1) + [last] if count else []

    def stage_tables(self, env: Environment, lengths: list[float]) -> list[TransitionTables]:
        """Tables for each stage of a sweep, from the cache; normalisers of the full interval."""
        full = self.tables(env)
        norms = (full.energy_norm_j, full.time_norm_s)
        out = []
        for length in lengths:
            if abs(length - env.interval_m) <= 1e-9 * env.interval_m:
                out.append(full)
            else:
                other = Environment(length, env.air_density_kgm3, env.headwind_mps)
                out.append(build_tables(self.model, self.grid, self.limits, other, norms))
        return out

    def replan(
        self, v0_mps: float, remaining_m: float, lam: float, env: Environment, *, clamp_start: bool = True
    ) -> PlanResult:
        """The sweep for a vehicle at an interval boundary, ``remaining_m`` from the goal.

        Far from the goal: the horizon sweep with terminal cost. Once the goal lies within
        the horizon, or within the distance the vehicle may need to stop
        (:meth:`final_stages`): the finite-stage sweep over the remaining intervals,
        ending at rest.

        A real vehicle lags its set-points and may reach a boundary faster than any plan
        that still stops at B allows. With ``clamp_start`` the sweep then starts from the
        fastest speed that can still stop there (the vehicle brakes to it at its limits)
        and the result's ``status`` says so; without it, :class:`PlanInfeasible` is raised.
        """
        try:
            return self._replan(v0_mps, remaining_m, lam, env)
        except PlanInfeasible:
            if not clamp_start:
                raise
            v_ok = self.max_start_speed(remaining_m, env)
            if v_ok is None or v_ok >= v0_mps:
                raise
            result = self._replan(v_ok, remaining_m, lam, env)
            return dataclasses.replace(result, status=f"start clamped from {v0_mps:.2f} to {v_ok:.2f} m/s")

    def max_start_speed(self, remaining_m: float, env: Environment) -> float | None:
        """Fastest grid speed from which rest at ``remaining_m`` ahead is still reachable."""
        lengths = self.final_lengths(remaining_m, env.interval_m, self.grid.v_max_mps)
        if not lengths:
            return None
        sets = stoppable_sets(self.tables(env), self.stage_tables(env, lengths[-1:])[0])
        ok = np.flatnonzero(sets[min(len(lengths), len(sets) - 1)])
        return float(self.grid.speeds[ok[-1]]) if ok.size else None

    def _replan(self, v0_mps: float, remaining_m: float, lam: float, env: Environment) -> PlanResult:
        lengths = self.final_lengths(remaining_m, env.interval_m, v0_mps)
        if not lengths:
            raise InvalidArgument(f"the goal is already reached (remaining {remaining_m:.3f} m)")
        if len(lengths) > self.final_stages(env, lengths[-1]):
            return sweep(
                v0_mps,
                [self.tables(env)] * self.horizon_stages,
                lam,
                final=False,
                terminal_factor=self.terminal_factor,
                terminal=self.terminal,
            )
        return sweep(v0_mps, self.stage_tables(env, lengths), lam, final=True)

    def final_stages(self, env: Environment, last_interval_m: float) -> int:
        """How many intervals before the goal the finite-stage sweep takes over.

        The horizon, or more when stopping from the fastest grid speed needs more intervals
        than a horizon holds (a 10 m horizon cannot see a goal that takes 24 m to stop for).
        """
        sets = stoppable_sets(self.tables(env), self.stage_tables(env, [last_interval_m])[0])
        return max(self.horizon_stages, len(sets) - 1)

    def global_optimum(self, distance_m: float, lam: float, env: Environment, v0_mps: float = 0.0) -> PlanResult:
        """One finite-stage sweep over the whole journey: the best any planner can do on this model."""
        lengths = self.final_lengths(distance_m, env.interval_m, v0_mps)
        if not lengths:
            raise InvalidArgument(f"distance must be > 0 m, got {distance_m}")
        return sweep(v0_mps, self.stage_tables(env, lengths), lam, final=True)
